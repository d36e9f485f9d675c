"""Where the models' visual meshes come from.

The model files refer to meshes as ``package://<name>/...``. Each name used
there has a provider here that returns the folder to register in Drake's
``PackageMap``. The meshes come from installed data packages; none is copied
into this repository. The PUMA 560's STL files are converted to OBJ in a
user cache folder on first use (see ``puma560_mesh_dir``).
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import PackageMap

from singularity_osc.models.user_cache import user_cache_dir


def example_robot_data_dir() -> Path:
    """The ``share/example-robot-data`` folder of the example-robot-data wheel.

    Its Panda ``.dae`` visuals (``robots/panda_description/meshes/visual``) sit
    on the Craig DH frames our Panda model uses.
    """
    dist = importlib.metadata.distribution("example-robot-data")
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not (path / "robots" / "panda_description").is_dir():
        raise FileNotFoundError(
            f"example-robot-data is installed but {path} has no "
            "robots/panda_description; reinstall example-robot-data"
        )
    return path


# Bump when the conversion below changes: the cache folder name includes it,
# so files written by an older version are never reused.
PUMA560_MESH_FORMAT = 1
PUMA560_LINKS = tuple(f"link{i}" for i in range(7))


def rtb_data_puma560_dir() -> Path:
    """The rtb-data wheel's ARTE PUMA 560 meshes (``link{0..6}.stl``).

    Metres, mesh i in standard-DH frame i, as our ``puma560.sdf`` needs.
    """
    dist = importlib.metadata.distribution("rtb-data")
    path = Path(str(dist.locate_file("rtbdata/meshes/UNIMATE/puma560")))
    if not (path / "link0.stl").is_file():
        raise FileNotFoundError(
            f"rtb-data is installed but {path} has no link0.stl; reinstall rtb-data"
        )
    return path


def read_stl(path: Path) -> np.ndarray:
    """The triangles of a binary or ASCII STL file, shape (n, 3, 3) [file units]."""
    data = Path(path).read_bytes()
    # rtb-data has both kinds (link0.stl is binary). A binary file's 80-byte
    # header may itself start with "solid", so decide by the size its triangle
    # count implies: 84 bytes + 50 per triangle.
    if len(data) >= 84:
        n = int.from_bytes(data[80:84], "little")
        if len(data) == 84 + 50 * n:
            record = np.dtype(
                [("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]
            )
            return np.frombuffer(data, record, n, 84)["v"].astype(float)
    coords = re.findall(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)", data)
    if not coords or len(coords) % 3:
        raise ValueError(f"{path}: not a binary or ASCII STL file")
    return np.array(coords, dtype=float).reshape(-1, 3, 3)


def write_obj(path: Path, triangles: np.ndarray, header: str = "") -> None:
    """Writes ``triangles`` (n, 3, 3) to ``path`` as OBJ, atomically.

    Shared vertices are merged (exact matches) and each face gets its own
    normal, which Drake's render engines require in OBJ files. Zero-area
    triangles are dropped. The file appears under its name only once it is
    complete (temp file + ``os.replace``), so parallel writers are safe.
    """
    vertices, index = np.unique(triangles.reshape(-1, 3), axis=0, return_inverse=True)
    faces = index.reshape(-1, 3)
    n = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    norm = np.linalg.norm(n, axis=1)
    keep = norm > 0
    faces, n = faces[keep] + 1, n[keep] / norm[keep, None]  # OBJ counts from 1
    lines = [f"# {line}" for line in header.splitlines()]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in n]
    lines += [
        f"f {a}//{k} {b}//{k} {c}//{k}" for k, (a, b, c) in enumerate(faces, start=1)
    ]
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)  # mkstemp's 0600 would hide a shared cache
        with os.fdopen(fd, "w") as f:
            f.write("\n".join(lines) + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def puma560_mesh_dir() -> Path:
    """A folder with ``link0.obj .. link6.obj``, converted on first use.

    Meshcat cannot show STL, so the rtb-data STL files are converted once into
    the cache folder (named after the format version and the rtb-data
    version); later calls find the files and return at once.
    """
    version = importlib.metadata.version("rtb-data")
    folder = user_cache_dir() / f"puma560-obj-v{PUMA560_MESH_FORMAT}-rtbdata{version}"
    missing = [name for name in PUMA560_LINKS if not (folder / f"{name}.obj").is_file()]
    if missing:
        source = rtb_data_puma560_dir()
        folder.mkdir(parents=True, exist_ok=True)
        for name in missing:
            header = (
                f"{name} of the Unimation PUMA 560 (ARTE mesh, metres, standard-DH"
                f" frame {name[4:]}),\nconverted from rtb-data {version}"
                f" rtbdata/meshes/UNIMATE/puma560/{name}.stl by singularity_osc."
            )
            write_obj(folder / f"{name}.obj", read_stl(source / f"{name}.stl"), header)
    return folder


# Filled in for every package name that a model file uses.
MESH_PACKAGES: dict[str, Callable[[], Path]] = {
    "example-robot-data": example_robot_data_dir,
    "singularity_osc_puma560": puma560_mesh_dir,
}


def register_mesh_packages(package_map: PackageMap, names: Iterable[str]) -> None:
    """Adds each ``package://`` name in ``names`` to ``package_map``."""
    for name in names:
        if package_map.Contains(name):
            continue
        try:
            provider = MESH_PACKAGES[name]
        except KeyError:
            raise ValueError(f"no mesh provider for package {name!r}") from None
        package_map.Add(name, str(provider()))
