"""Shared fixtures: a per-session scene-bank cache and small synthetic scenes."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest

if "HYDRACOLLAB_CACHE" not in os.environ:
    os.environ["HYDRACOLLAB_CACHE"] = tempfile.mkdtemp(prefix="hydracollab-test-cache-")
os.environ.setdefault("MPLBACKEND", "Agg")

from hydracollab_env.world.scene import Frame  # noqa: E402


def install_package(tmp_path, name: str, code: str, entry_points: dict) -> str:
    """Install a one-module package `name` (its ``__init__`` is `code`) with `entry_points`
    ``{group: {entry name: "module:Attr"}}`` into a folder of its own, as a user's plug-in is installed;
    the folder, for PYTHONPATH."""
    import subprocess
    import sys

    pkg = tmp_path / "pkg"
    (pkg / name).mkdir(parents=True)
    (pkg / name / "__init__.py").write_text(code)
    groups = "".join(
        f'[project.entry-points."{group}"]\n' + "".join(f'{k} = "{v}"\n' for k, v in entries.items())
        for group, entries in entry_points.items()
    )
    (pkg / "pyproject.toml").write_text(
        '[build-system]\nrequires = ["setuptools>=64"]\nbuild-backend = "setuptools.build_meta"\n'
        f'[project]\nname = "{name.replace("_", "-")}"\nversion = "0.1"\n' + groups
    )
    site = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--target", str(site)]
    subprocess.run([*pip, str(pkg)], check=True, capture_output=True, timeout=300)
    return str(site)


#: small banks so the suite builds them in seconds
SMALL = {"scene": {"split": "test", "bank_episodes": {"train": 2, "test": 3}}, "episode": {"max_cycles": 12}}


def synthetic_frame(
    boxes, agent_pose, agent_vehicle, heights=None, trucks=None, seed: int = 0, index: int = 0
) -> Frame:
    """A hand-made frame: boxes (N, 5), agent poses (A, 3), agent_vehicle (A,) (-1 = RSU)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    n = len(boxes)
    return Frame(
        index=index,
        episode_seed=seed,
        boxes=boxes,
        heights=np.full(n, 1.5) if heights is None else np.asarray(heights, dtype=np.float64),
        is_truck=np.zeros(n, dtype=bool) if trucks is None else np.asarray(trucks, dtype=bool),
        agent_pose=np.asarray(agent_pose, dtype=np.float64),
        agent_vehicle=np.asarray(agent_vehicle, dtype=np.int64),
    )


def live_frame(config, seed: int, steps: int) -> Frame:
    """Frame `steps` of the live highway-env scene `seed`."""
    from hydracollab_env.world.scene import LiveScene

    scene = LiveScene(config)
    frame = scene.reset(seed)
    for _ in range(steps):
        frame = scene.advance()
    return frame


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items) -> None:
    """A claims test is a slow one too: ``-m slow`` runs every test the fast tier leaves out, and
    ``-m "slow and not claims"`` what CI runs on every submission (``.ci/run``)."""
    for item in items:
        if item.get_closest_marker("claims") is not None:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def small_overrides() -> dict:
    return {k: dict(v) for k, v in SMALL.items()}
