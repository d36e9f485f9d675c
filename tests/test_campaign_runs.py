"""Campaigns that lose nothing: the journal, ``--resume``, Ctrl-C, and worker
processes that die (killed by the test, or by their trial) locally and on a
Dask cluster of separate processes."""

from __future__ import annotations

import functools
import importlib.util
import json
import math
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import campaign_faults
import pytest

from singularity_osc import cli
from singularity_osc.analysis import campaign as dut
from singularity_osc.core.osc import VARIANTS

HAVE_DASK = importlib.util.find_spec("dask") is not None and (
    importlib.util.find_spec("distributed") is not None
)
TESTS = Path(__file__).resolve().parent
ROBOT, SEED, DURATION, TRIALS = "puma560", 4, 0.05, 6
ONE = ("paper",)  # the campaigns here run one controller (cheap)
CLI = [sys.executable, "-m", "singularity_osc.cli"]


def findings(summary: dict) -> dict:
    """The summary without the keys about how the campaign was run."""
    return {k: v for k, v in summary.items() if k not in dut.SUMMARY_RUN_KEYS}


def without_timing(trial: dict) -> dict:
    return {k: v for k, v in trial.items() if k not in dut.TIMING_KEYS}


def journal_lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def undisturbed():
    """(summary, trials) of the campaign ROBOT, SEED, DURATION, TRIALS run
    undisturbed in this process."""
    return dut.run_campaign(
        ROBOT, TRIALS, seed=SEED, duration=DURATION, variants=ONE, workers=0
    )


def kill_when_marked(marker: Path) -> threading.Thread:
    """Starts a thread that SIGKILLs the process whose id ``marker`` gets."""

    def kill():
        os.kill(campaign_faults.wait_for_marker(marker), signal.SIGKILL)

    thread = threading.Thread(target=kill, daemon=True)
    thread.start()
    return thread


def run_cli(capsys, argv: list[str]):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


# --- the journal ----------------------------------------------------------------------


def outcome(index: int, **trial) -> dut.TrialOutcome:
    return dut.TrialOutcome(index, 1, trial={"index": index, **trial})


def test_journal_keeps_each_outcome_and_tolerates_a_half_written_last_line(
    tmp_path,
):
    path = tmp_path / "c.trials.jsonl"
    identity = dut.CampaignIdentity.of(ROBOT, SEED, DURATION, 4, ONE)
    journal, before = dut.open_journal(path, identity, resume=False)
    assert before.header is None and before.outcomes == {}
    journal.write(outcome(2, x=math.nan))
    journal.write(dut.TrialOutcome(0, 3, lost="its worker process died"))
    journal.close()
    lines = journal_lines(path)
    assert lines[0]["journal"] == "singularity-osc campaign"
    assert lines[0]["format"] == 2
    keys = ("robot", "seed", "duration", "trials", "controllers")
    assert {k: lines[0][k] for k in keys} == {
        "robot": ROBOT,
        "seed": SEED,
        "duration": DURATION,
        "trials": 4,
        "controllers": ["paper"],
    }
    assert lines[1] == {
        "index": 2,
        "controller": "paper",
        "attempts": 1,
        "trial": {"index": 2, "x": None},
    }
    # A killed writer: the last line is cut short.
    with path.open("ab") as f:
        f.write(b'{"index": 3, "attempts": 1, "trial": {"ind')
    contents = dut.read_journal(path)
    assert contents.dropped_partial_line
    assert sorted(contents.outcomes) == [(0, "paper"), (2, "paper")]
    assert not contents.outcomes[0, "paper"].done
    assert contents.outcomes[2, "paper"].done

    journal, before = dut.open_journal(path, identity, resume=True)
    assert sorted(before.outcomes) == [(0, "paper"), (2, "paper")]
    journal.write(outcome(0))  # the lost trial, run again
    journal.write(outcome(3))
    journal.close()
    contents = dut.read_journal(path)
    assert not contents.dropped_partial_line
    assert len(journal_lines(path)) == 5  # header, 2, 0 lost, 0, 3: valid JSONL
    assert [i for i, _ in sorted(contents.outcomes)] == [0, 2, 3]
    assert contents.done == 3
    assert contents.outcomes[0, "paper"].done  # a done line wins over a lost one
    # The runs of one index with two controllers are two records.
    journal, _ = dut.open_journal(path, identity, resume=True)
    journal.write(dut.TrialOutcome(3, 1, trial={"index": 3}, controller="damped"))
    journal.close()
    contents = dut.read_journal(path)
    assert contents.done == 4
    assert contents.outcomes[3, "damped"].controller == "damped"


def test_journal_of_another_campaign_or_damaged_is_refused(tmp_path):
    path = tmp_path / "c.trials.jsonl"
    identity = dut.CampaignIdentity.of(ROBOT, SEED, DURATION, 4, ONE)
    dut.open_journal(path, identity, resume=False)[0].close()
    with pytest.raises(dut.JournalExists, match="exists"):
        dut.open_journal(path, identity, resume=False)
    other = dut.CampaignIdentity.of(ROBOT, SEED + 1, DURATION, 4, ONE)
    with pytest.raises(dut.JournalError, match="seed: 4 in the journal, 5 here"):
        dut.open_journal(path, other, resume=True)
    two = dut.CampaignIdentity.of(ROBOT, SEED, DURATION, 4, ("paper", "damped"))
    with pytest.raises(
        dut.JournalError,
        match="controllers: paper in the journal, paper,damped here",
    ):
        dut.open_journal(path, two, resume=True)
    with path.open("a") as f:
        f.write("not json\n")
        f.write(outcome(1).json_line() + "\n")
    with pytest.raises(dut.JournalError, match="line 2 is not a journal record"):
        dut.read_journal(path)
    stranger = tmp_path / "other.jsonl"
    stranger.write_text('{"a": 1}\n')
    with pytest.raises(dut.JournalError, match="not a campaign journal"):
        dut.read_journal(stranger)


def test_cli_default_retries_are_the_runners():
    from singularity_osc.cli import campaign as command

    assert command.DEFAULT_RETRIES == dut.DEFAULT_RETRIES


def test_cli_journal_errors_are_one_line(capsys, tmp_path):
    journal = tmp_path / "c.json.trials.jsonl"
    identity = dut.CampaignIdentity.of(ROBOT, 0, DURATION, 2, ONE)
    dut.open_journal(journal, identity, resume=False)[0].close()
    base = ["campaign", "--robot", ROBOT, "--duration", str(DURATION)]
    base += ["--controllers", "paper"]
    out_file = ["--out", str(tmp_path / "c.json")]
    for argv, message in [
        (
            [*base, "--trials", "3", *out_file, "--resume"],
            "is of another campaign: trials: 2 in the journal, 3 here",
        ),
        (
            [*base[:-2], "--trials", "2", *out_file, "--resume"],
            "is of another campaign: controllers: paper in the journal, "
            f"{','.join(VARIANTS)} here",
        ),
        (
            [*base, "--trials", "2", *out_file],
            "exists (0 of 2 runs done); add --resume to continue it",
        ),
        ([*base, "--trials", "2", "--resume"], "--resume needs the journal"),
        ([*base, "--trials", "2", "--retries", "-1"], "--retries must be at least 0"),
    ]:
        code, out, err = run_cli(capsys, argv)
        assert code == 2 and out == "", argv
        assert err.count("\n") == 1 and message in err, err
        assert err.startswith("singularity-osc campaign: error: ")


# --- local workers -------------------------------------------------------------------


def test_exit_codes_are_described():
    from singularity_osc.analysis.campaign.runners import describe_exit

    assert describe_exit(-signal.SIGKILL) == (
        "was killed by SIGKILL (kill -9, or the out-of-memory killer)"
    )
    assert describe_exit(-signal.SIGSEGV) == "was killed by SIGSEGV (a crash)"
    assert describe_exit(1) == "exited with code 1"
    assert describe_exit(None) == "died"


def test_killed_local_worker_costs_only_the_trial_it_ran(tmp_path, undisturbed):
    reference, reference_trials = undisturbed
    marker = tmp_path / "hang-2"
    trial = functools.partial(
        campaign_faults.hang_once, hang_index=2, marker_dir=str(tmp_path)
    )
    killer = kill_when_marked(marker)
    messages = []
    journal = tmp_path / "c.trials.jsonl"
    summary, trials = dut.run_campaign(
        ROBOT,
        TRIALS,
        seed=SEED,
        duration=DURATION,
        variants=ONE,
        workers=2,
        journal=journal,
        report=messages.append,
        trial=trial,
    )
    killer.join(timeout=1)
    assert marker.exists()
    assert findings(summary) == findings(reference)
    assert summary["retried_runs"] == 1 and summary["lost_runs"] == 0
    assert [without_timing(t) for t in trials] == [
        without_timing(t) for t in reference_trials
    ]
    (message,) = messages
    assert message.startswith(
        "trial 2 (paper): its worker process was killed by SIGKILL"
    )
    assert "running it again on a fresh worker (retry 1 of 2)" in message
    records = journal_lines(journal)[1:]
    assert sorted(r["index"] for r in records) == list(range(TRIALS))
    assert {r["index"]: r["attempts"] for r in records}[2] == 2


def test_trial_that_kills_every_worker_is_lost_with_its_reason(tmp_path, undisturbed):
    journal = tmp_path / "c.trials.jsonl"
    trial = functools.partial(campaign_faults.exit_at, bad_index=1)
    messages = []
    summary, trials = dut.run_campaign(
        ROBOT,
        3,
        seed=SEED,
        duration=DURATION,
        variants=ONE,
        workers=2,
        retries=1,
        journal=journal,
        report=messages.append,
        trial=trial,
    )
    reason = "its worker process exited with code 1 on each of its 2 attempts"
    assert summary["trials"] == 3 and [t["index"] for t in trials] == [0, 2]
    paper = summary["by_controller"]["paper"]
    assert paper["runs"] == 3
    assert paper["lost_runs"] == 1 and paper["lost_trials"] == [1]
    assert summary["lost_runs"] == 1 and paper["failed_runs"] == 1
    assert summary["failed_runs"] == 1 and summary["retried_runs"] == 1
    assert paper["errors"] == [f"trial 1: {reason}"]
    assert summary["errors"] == [f"paper: trial 1: {reason}"]
    assert messages == [
        "trial 1 (paper): its worker process exited with code 1 (pid "
        + messages[0].split("(pid ")[1],
        f"trial 1 (paper) is lost: {reason}",
    ]
    lost = {"index": 1, "controller": "paper", "attempts": 2, "lost": reason}
    assert lost in journal_lines(journal)

    # --resume runs the lost trial again (here with a trial that works).
    resumed, trials = dut.run_campaign(
        ROBOT,
        3,
        seed=SEED,
        duration=DURATION,
        variants=ONE,
        workers=1,
        journal=journal,
        resume=True,
    )
    reference = dut.run_campaign(
        ROBOT, 3, seed=SEED, duration=DURATION, variants=ONE, workers=0
    )[0]
    assert findings(resumed) == findings(reference)
    assert resumed["retried_runs"] == 1  # trial 1: 2 attempts, then 1 more
    assert dut.read_journal(journal).outcomes[1, "paper"].attempts == 3


def test_trial_function_that_raises_is_lost_at_once():
    trial = functools.partial(campaign_faults.raise_at, bad_index=0)
    for workers in (0, 1):
        messages = []
        outcomes = dut.run_local(
            ROBOT,
            2,
            seed=SEED,
            duration=DURATION,
            variants=ONE,
            workers=workers,
            report=messages.append,
            trial=trial,
        )
        assert [(o.index, o.attempts, o.done) for o in outcomes] == [
            (0, 1, False),
            (1, 1, True),
        ]
        assert outcomes[0].lost == (
            "the trial function raised ValueError: trial 0 is broken on purpose"
        )


# --- Ctrl-C and --resume through the command ------------------------------------------


def wait_for_lines(path: Path, count: int, process, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not (path.exists() and len(path.read_bytes().splitlines()) >= count):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.02)


def stopped_with_resume_command(stderr: str, journal: Path, trials: int, argv):
    """Checks what a stopped ``singularity-osc campaign`` printed: the runs
    its journal holds and the command that resumes it; returns (runs done,
    that command)."""
    done = len(journal_lines(journal)) - 1
    first, command = stderr.strip().splitlines()
    assert first == (
        f"singularity-osc campaign: interrupted; {done} of {trials} runs done, "
        f"kept in {journal}; resume with:"
    )
    assert shlex.split(command) == ["singularity-osc", *argv, "--resume"]
    return done, command


def test_interrupted_campaign_resumes_to_the_uninterrupted_summary(tmp_path):
    seed, trials, duration = 2, 24, 0.3
    out = tmp_path / "c.json"
    journal = tmp_path / "c.json.trials.jsonl"
    argv = [
        *f"campaign --robot {ROBOT} --trials {trials} --seed {seed}".split(),
        *f"--duration {duration} --controllers paper".split(),
        *f"--workers 2 --out {out} --json".split(),
    ]
    process = subprocess.Popen(
        [*CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    wait_for_lines(journal, 1 + 3, process)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert stdout == "" and not out.exists()
    done, command = stopped_with_resume_command(stderr, journal, trials, argv)
    assert 3 <= done < trials

    resumed = subprocess.run(
        [*CLI, *shlex.split(command)[1:]], capture_output=True, text=True, timeout=300
    )
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads(resumed.stdout)
    assert summary["runs_per_second"] * summary["wall_time_s"] == pytest.approx(
        trials - done
    )
    reference, reference_trials = dut.run_campaign(
        ROBOT, trials, seed=seed, duration=duration, variants=ONE, workers=0
    )
    assert findings(summary) == json.loads(json.dumps(findings(reference)))
    document = json.loads(out.read_text())
    assert [without_timing(t) for t in document["trials"]] == json.loads(
        json.dumps([without_timing(t) for t in reference_trials])
    )


def test_sigterm_stops_the_command_as_ctrl_c_does(tmp_path):
    """``kill`` (or a batch scheduler's time limit) of a running
    ``singularity-osc campaign``: its workers stop, the journal is kept and
    the resume command printed; exit code 143 (128 + SIGTERM)."""
    psutil = pytest.importorskip("psutil")
    trials = 24
    out = tmp_path / "c.json"
    journal = tmp_path / "c.json.trials.jsonl"
    argv = [
        *f"campaign --robot {ROBOT} --trials {trials} --seed 4".split(),
        *"--duration 0.3 --controllers paper --workers 2".split(),
        *f"--out {out} --json".split(),
    ]
    process = subprocess.Popen(
        [*CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    wait_for_lines(journal, 1 + 2, process)
    workers = psutil.Process(process.pid).children(recursive=True)
    assert workers
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 143, stderr
    assert stdout == "" and not out.exists()
    done, _ = stopped_with_resume_command(stderr, journal, trials, argv)
    assert 2 <= done < trials
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert alive == []


def test_worker_killed_under_the_command_loses_nothing(tmp_path):
    """The issue's case: ``kill -9`` of one worker process of a running
    ``singularity-osc campaign`` (found among its children)."""
    psutil = pytest.importorskip("psutil")
    seed, trials, duration = 3, 12, 0.3
    journal = tmp_path / "c.trials.jsonl"
    argv = [
        *f"campaign --robot {ROBOT} --trials {trials} --seed {seed}".split(),
        *f"--duration {duration} --controllers paper".split(),
        *f"--workers 2 --json --journal {journal}".split(),
    ]
    process = subprocess.Popen(
        [*CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    wait_for_lines(journal, 1 + 2, process)
    workers = [
        p
        for p in psutil.Process(process.pid).children()
        if "spawn_main" in " ".join(p.cmdline())
    ]
    assert len(workers) == 2
    workers[0].kill()
    stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr
    summary = json.loads(stdout)
    reference = dut.run_campaign(
        ROBOT, trials, seed=seed, duration=duration, variants=ONE, workers=0
    )[0]
    assert findings(summary) == json.loads(json.dumps(findings(reference)))
    assert summary["lost_runs"] == 0
    # The worker was running a trial unless it was killed in the moment
    # between two: then there was nothing to retry.
    assert summary["retried_runs"] <= 1
    if summary["retried_runs"]:
        # Usually the killed worker's own death is reported; in about 1 of 3
        # runs on a loaded 2-core machine the retried run's worker is
        # reported as "exited with code 1" and the pool is restarted ("all
        # worker processes died before they started a run") instead: the
        # kill seems to catch the worker inside pebble's shared channel
        # (not diagnosed further). Either way the run is retried, nothing is
        # lost and the summary is the undisturbed one (above).
        assert re.search(
            r"its worker process (was killed by SIGKILL|exited with code \d+)"
            r".*\(pid \d+\); running it again on a fresh worker",
            stderr,
        ), stderr
    assert len(journal_lines(journal)) == 1 + trials


# --- a Dask cluster of separate processes --------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A scheduler and two workers (one process, one thread each), started
    as ``dask scheduler`` and ``dask worker`` commands on loopback. The
    scheduler gives up on a task after 2 workers died under it
    (allowed-failures 1) and queues no task behind a running one
    (worker-saturation 1.0), so that its retry counts are exact."""
    dask = Path(sys.executable).with_name("dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path_factory.mktemp("dask")  # the processes' output
    env = dict(
        os.environ,
        DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="1",
        DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION="1.0",
        PYTHONPATH=os.pathsep.join(
            [str(TESTS), *filter(None, [os.environ.get("PYTHONPATH")])]
        ),
    )
    worker = [dask, "worker", address, "--nthreads", "1", "--nworkers", "1"]
    worker += ["--host", "127.0.0.1", "--no-dashboard", "--local-directory", str(logs)]
    commands = [
        [
            dask,
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--no-dashboard",
        ],
        *[[*worker, "--name", f"w{k}"] for k in range(2)],
    ]
    processes = []
    try:
        for k, command in enumerate(commands):
            with (logs / f"{k}.log").open("w") as log:
                processes.append(
                    subprocess.Popen(
                        command,
                        env=env,
                        stdin=subprocess.DEVNULL,
                        stdout=log,
                        stderr=subprocess.STDOUT,
                    )
                )
            if k == 0:
                wait_for_port(port, processes[0])
        from dask.distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(processes):  # the workers first, then the scheduler
            p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def wait_for_port(port: int, process, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while True:
        assert process.poll() is None, "the scheduler exited"
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            assert time.monotonic() - t0 < timeout, "the scheduler does not listen"
            time.sleep(0.1)


@pytest.mark.dask
@pytest.mark.skipif(not HAVE_DASK, reason="dask.distributed is not installed")
def test_dask_worker_killed_mid_campaign_is_survived(
    tmp_path, dask_cluster, undisturbed
):
    reference, reference_trials = undisturbed
    marker = tmp_path / "hang-3"
    trial = functools.partial(
        campaign_faults.hang_once, hang_index=3, marker_dir=str(tmp_path)
    )
    killer = kill_when_marked(marker)
    journal = tmp_path / "c.trials.jsonl"
    messages = []
    summary, trials = dut.run_campaign(
        ROBOT,
        TRIALS,
        seed=SEED,
        duration=DURATION,
        variants=ONE,
        dask_scheduler=dask_cluster,
        journal=journal,
        report=messages.append,
        trial=trial,
    )
    killer.join(timeout=1)
    assert marker.exists()
    assert findings(summary) == findings(reference)
    assert summary["retried_runs"] == 1 and summary["lost_runs"] == 0
    assert [without_timing(t) for t in trials] == [
        without_timing(t) for t in reference_trials
    ]
    assert messages == [
        "trial 3 (paper): 1 Dask worker(s) were lost while they held it; the "
        "scheduler ran it again"
    ]
    records = journal_lines(journal)[1:]
    assert sorted(r["index"] for r in records) == list(range(TRIALS))
    assert {r["index"]: r["attempts"] for r in records}[3] == 2


@pytest.mark.dask
@pytest.mark.skipif(not HAVE_DASK, reason="dask.distributed is not installed")
def test_dask_trial_that_kills_every_worker_ends_as_killed_worker(
    dask_cluster, undisturbed
):
    trial = functools.partial(campaign_faults.exit_at, bad_index=0)
    summary, trials = dut.run_campaign(
        ROBOT,
        3,
        seed=SEED,
        duration=DURATION,
        variants=ONE,
        dask_scheduler=dask_cluster,
        report=lambda message: None,
        trial=trial,
    )
    assert [t["index"] for t in trials] == [1, 2]
    assert summary["by_controller"]["paper"]["lost_trials"] == [0]
    assert summary["failed_runs"] == 1
    (error,) = summary["errors"]
    assert error.startswith(
        "paper: trial 0: its Dask worker died on each of its 2 attempts "
        "(KilledWorker; the last one: tcp://127.0.0.1:"
    )
    # Trial 0 at least; with fewer tasks than twice the threads the
    # scheduler assigns them all at once, so a worker that died may have held
    # another one next.
    assert summary["retried_runs"] >= 1
    assert [without_timing(t) for t in trials] == [
        without_timing(t) for t in undisturbed[1][1:3]
    ]
