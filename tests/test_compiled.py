"""The compiled per-tick numerics (``core.compiled``): each compiled function
against an independent oracle and against its own uncompiled Python (the
two agree to rounding), and the cache folder (the user's, read-only
installs, no recompilation in a second process)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from robot_cases import random_configurations

from singularity_osc.core import compiled
from singularity_osc.core.kinematics import mass_matrix
from singularity_osc.core.robot_quantities import (
    _cholesky_and_inverse,
    cholesky_and_inverse,
)
from singularity_osc.core.validation import _all_finite, all_finite
from singularity_osc.models.user_cache import user_cache_dir

PACKAGE_PARENT = str(Path(compiled.__file__).parents[2])


def spd(n: int, seed: int, condition: float = 1e3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (Q * np.geomspace(1.0, 1.0 / condition, n)) @ Q.T


def oracle_cases():
    for n in range(1, 8):
        for seed in range(3):
            yield spd(n, seed)
    yield spd(7, 9, condition=1e8)


def test_cholesky_and_inverse_against_numpy():
    for A in oracle_cases():
        L, A_inv = cholesky_and_inverse(A)
        np.testing.assert_allclose(L, np.linalg.cholesky(A), rtol=0, atol=1e-12)
        assert np.array_equal(L, np.tril(L))
        scale = np.abs(np.linalg.inv(A)).max()
        cond = np.linalg.cond(A)
        np.testing.assert_allclose(
            A_inv, np.linalg.inv(A), rtol=0, atol=1e-15 * cond * scale
        )
        assert np.array_equal(A_inv, A_inv.T)


def test_cholesky_and_inverse_of_the_robots_mass_matrices(robot_name, plant_of):
    plant, info, context = plant_of(robot_name)
    for q in random_configurations(info, 5, seed=11):
        plant.SetPositions(context, q)
        A = mass_matrix(plant, context)
        L, A_inv = cholesky_and_inverse(A)
        np.testing.assert_allclose(L @ L.T, A, rtol=0, atol=1e-12 * np.abs(A).max())
        np.testing.assert_allclose(A_inv @ A, np.eye(len(A)), rtol=0, atol=1e-9)
        np.testing.assert_allclose(L, np.linalg.cholesky(A), rtol=0, atol=1e-12)


def test_compiled_and_uncompiled_agree_to_rounding():
    python = compiled.uncompiled(_cholesky_and_inverse)
    assert python is not _cholesky_and_inverse  # really compiled here
    for A in oracle_cases():
        L, A_inv, info = _cholesky_and_inverse(A)
        L_py, A_inv_py, info_py = python(A)
        assert info == info_py == 0
        np.testing.assert_allclose(L, L_py, rtol=1e-14, atol=0)
        np.testing.assert_allclose(A_inv, A_inv_py, rtol=1e-14, atol=0)


@pytest.mark.parametrize(
    "A",
    [
        np.diag([1.0, 2.0, 0.0]),
        np.diag([1.0, -2.0, 3.0]),
        np.array([[1.0, 2.0], [2.0, 1.0]]),
        np.diag([1.0, np.nan]),
    ],
)
def test_not_positive_definite_is_an_error(A):
    with pytest.raises(ValueError, match="not positive definite"):
        cholesky_and_inverse(A)


def test_uses_only_the_lower_triangle_and_any_memory_order():
    A = spd(6, 4)
    upper_garbage = A + np.triu(np.full_like(A, 5.0), 1)
    L, A_inv = cholesky_and_inverse(np.asfortranarray(upper_garbage))
    L0, A_inv0 = cholesky_and_inverse(A)
    np.testing.assert_array_equal(L, L0)
    np.testing.assert_array_equal(A_inv, A_inv0)


# --- the cache ---------------------------------------------------------------

PROBE = (
    "from singularity_osc.core import compiled;"
    "from singularity_osc.core import robot_quantities as rq;"
    "s = rq._cholesky_and_inverse.stats;"
    "print(compiled.cache_folder(), sum(s.cache_hits.values()),"
    " sum(s.cache_misses.values()))"
)


def run_python(code: str, environment: dict) -> list[str]:
    """The words ``code`` prints, run in a fresh interpreter."""
    environment = dict(environment, PYTHONPATH=PACKAGE_PARENT)
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=environment,
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.split()


def probe(**env) -> list[str]:
    environment = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA")}
    environment.pop("SINGULARITY_OSC_CACHE_DIR", None)
    environment.update(env)
    return run_python(PROBE, environment)


def test_cache_folder_defaults_to_the_users_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("SINGULARITY_OSC_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compiled.compiled_cache_dir() == tmp_path / "singularity_osc" / "numba"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert compiled.compiled_cache_dir() == (
        tmp_path / ".cache" / "singularity_osc" / "numba"
    )
    monkeypatch.setenv("SINGULARITY_OSC_CACHE_DIR", str(tmp_path / "x"))
    assert compiled.compiled_cache_dir() == tmp_path / "x" / "numba"


def test_meshes_and_compiled_code_share_one_cache_folder(monkeypatch, tmp_path):
    # One definition (models.user_cache): the PUMA's converted meshes and the
    # compiled code moved with the same variables.
    for name in ("SINGULARITY_OSC_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    for setting in ({}, {"XDG_CACHE_HOME": "xdg"}, {"SINGULARITY_OSC_CACHE_DIR": "o"}):
        for name, value in setting.items():
            monkeypatch.setenv(name, str(tmp_path / value))
        assert compiled.compiled_cache_dir().parent == user_cache_dir()
        assert str(user_cache_dir()).startswith(str(tmp_path))


def test_a_second_process_loads_the_cache_instead_of_compiling(tmp_path):
    first = probe(SINGULARITY_OSC_CACHE_DIR=str(tmp_path))
    assert first == [str(tmp_path / "numba"), "0", "1"]
    assert list((tmp_path / "numba").rglob("*.nbi"))
    second = probe(SINGULARITY_OSC_CACHE_DIR=str(tmp_path))
    assert second == [str(tmp_path / "numba"), "1", "0"]


def test_numba_cache_dir_set_by_the_user_wins(tmp_path):
    out = probe(
        SINGULARITY_OSC_CACHE_DIR=str(tmp_path / "ours"),
        NUMBA_CACHE_DIR=str(tmp_path / "theirs"),
    )
    assert out[0] == str(tmp_path / "theirs")
    assert list((tmp_path / "theirs").rglob("*.nbi"))
    assert not (tmp_path / "ours").exists()


def test_no_writable_cache_folder_still_works(tmp_path):
    # A folder that cannot be made (its parent is a file): even as root.
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = probe(SINGULARITY_OSC_CACHE_DIR=str(blocker / "cache"))
    assert out == ["None", "0", "1"]  # compiled in the process, uncached


def test_disable_jit_runs_the_python():
    code = (
        "import numpy as np;"
        "from singularity_osc.core import robot_quantities as rq;"
        "L, A_inv = rq.cholesky_and_inverse(np.diag([4.0, 9.0]));"
        "print(type(rq._cholesky_and_inverse).__name__, L[1, 1], A_inv[0, 0])"
    )
    out = run_python(code, dict(os.environ, NUMBA_DISABLE_JIT="1"))
    assert out == ["function", "3.0", "0.25"]


def test_all_finite_against_numpy():
    # The compiled loop for ports' float vectors, numpy for anything else:
    # both agree with numpy's isfinite on every entry.
    rng = np.random.default_rng(3)
    cases = [rng.standard_normal(7), np.zeros(0), np.array([1e308, 1e308])]
    for bad in (np.nan, np.inf, -np.inf):
        for k in (0, 3, 6):
            x = rng.standard_normal(7)
            x[k] = bad
            cases.append(x)
    x = rng.standard_normal(14)
    x[3] = np.nan
    cases += [x[::2], x[1::2], x.reshape(2, 7), np.arange(5), [1.0, np.nan]]
    for x in cases:
        assert all_finite(x) == bool(np.all(np.isfinite(x))), x
    assert compiled.uncompiled(_all_finite)(cases[3]) is False
