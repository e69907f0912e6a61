"""Small helpers shared by several test files (a NumPy Elman network, checkpoint progress,
`dance` in this process and as subprocesses that run this checkout, YMCA angles made by the real stages)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
from click.testing import CliRunner
from conftest import REPO

from dance.cli import main
from imitation.architecture import FWD, INV, RP
from imitation.networks import NetShape, n_params
from imitation.targets import Targets
from mocap.angles import angles_stage
from mocap.ingest import ingest
from sim.joints import joint

RAW_YMCA = Path(__file__).resolve().parents[1] / "data" / "raw" / "ymca.tsv"
#: the shipped real Vicon Nexus treadmill walk (data/raw/README.md): the tests that use it never skip
NEXUS_GAIT = RAW_YMCA.parent / "nexus_treadmill_gait.c3d"


def sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


def unpack_elman(w, shape: NetShape):
    """The weight blocks of one Elman network in ``imitation.networks``' flat layout."""
    i, h, o = shape
    a = 0
    w_in = w[a:a + h * i].reshape(h, i); a += h * i
    w_ctx = w[a:a + h * h].reshape(h, h); a += h * h
    b_h = w[a:a + h]; a += h
    w_out = w[a:a + o * h].reshape(o, h); a += o * h
    return w_in, w_ctx, b_h, w_out, w[a:a + o]


def epochs_done(run_dir: Path) -> int:
    """Epochs in a run's checkpoint, or −1 while there is none (or it is being replaced)."""
    try:
        with np.load(run_dir / "checkpoint.npz", allow_pickle=False) as z:
            return int(z["epochs_done"])
    except (OSError, ValueError, KeyError):
        return -1


def weight_offsets(spec) -> dict:
    """Where each network's weights start in the flat weight vector: {(module, kind): offset},
    modules in order, each forward, inverse, predictor (``imitation.architecture``'s layout)."""
    shapes = {FWD: spec.forward, INV: spec.inverse, RP: spec.rp}
    offs, off = {}, 0
    for i in range(spec.n_modules):
        for kind in (FWD, INV, RP):
            offs[i, kind] = off
            off += n_params(shapes[kind])
    return offs


def cli(*args) -> tuple[int, str]:
    """`dance ARGS` in this process: exit code and stderr."""
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.stderr


def dance_command(*args: str) -> list[str]:
    """The command line of ``dance ARGS`` as a subprocess of this interpreter (use ``dance_env``)."""
    return [sys.executable, "-m", "dance", *map(str, args)]


def dance_env(hash_seed: int = 0, **extra: str) -> dict[str, str]:
    """The environment for ``dance_command``: this checkout (REPO) first on ``PYTHONPATH``, so
    the subprocess runs the code under test whatever the venv has installed; ``extra``
    variables added (``DANCE_TEST_KILL_AT=...``)."""
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": str(REPO) + (os.pathsep + path if path else ""),
            "PYTHONHASHSEED": str(hash_seed), **extra}


def make_ymca_angles(out_dir: Path) -> Path:
    """``out_dir/ymca.angles.csv`` made from the shipped data/raw/ymca.tsv by the real stages
    (`dance ingest` then `dance angles`, without recordings); returns its path."""
    markers = ingest(RAW_YMCA, out_dir, "ymca", rrd=False)
    return angles_stage(markers.markers_path, out_dir, rrd=False).csv_path


def rotations_about(axis, angle: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations about a fixed unit axis (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def joint_chain(q: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    """(n, 3, 3) the rotation of a chain of robot joints ``names`` at angles ``q`` (radians)."""
    R = np.eye(3)[None]
    for n in names:
        R = R @ rotations_about(joint(n).axis, q[n])
    return R


def two_joint_targets(steps: int) -> Targets:
    """A toy demonstration for the right arm: two smooth joint angles, two movements of half the steps each."""
    t = np.arange(steps)
    angles = np.stack([-0.5 + 0.4 * np.sin(t / 5.0), 0.6 + 0.3 * np.sin(t / 3.0)], axis=1)
    context = np.repeat(np.array([0, 1], dtype=np.int64), [steps // 2, steps - steps // 2])
    return Targets("toy", ("r_shoulder_x", "r_elbow_x"), angles, angles[0].copy(), context, ("a", "b"))
