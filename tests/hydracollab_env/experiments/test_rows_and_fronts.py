"""What the study scripts share: a row's names and frames file, and the fronts it is judged against."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hydracollab_env.experiments.fronts import ap_at_bytes, pareto_front
from hydracollab_env.experiments.rows import frames_path, gate_label, named_frames_path, param_key, short


def test_a_parameter_key_sorts_the_names_so_the_same_parameters_get_one_key():
    assert param_key({"type": "lidar", "cells": "adaptive"}) == param_key({"cells": "adaptive", "type": "lidar"})
    assert param_key({"type": "lidar", "cells": "adaptive"}) == "cells=adaptive,type=lidar"
    assert param_key({}) == "-"


def test_labels_name_the_gate_and_a_shipped_checkpoint_by_its_stem():
    assert gate_label("cells=adaptive,type=lidar") == "lidar (adaptive masks)"
    assert gate_label("type=radar") == "radar" and gate_label("-") == "random"
    assert short("checkpoint=checkpoints/v2xr/gamma_1.pt,threshold=0.3") == "checkpoint=gamma_1,threshold=0.3"
    assert short("checkpoint=/home/me/gamma_1.pt") == "checkpoint=/home/me/gamma_1.pt"  # a user's file keeps its path


@given(st.lists(st.text(min_size=1, max_size=12), min_size=1, max_size=3))
@settings(max_examples=100, deadline=None)
def test_a_named_frames_file_has_no_separator_of_a_label_in_its_name(names):
    path = named_frames_path(Path("out"), *names)
    assert path.parent == Path("out") / "frames" and path.suffix == ".npz"
    assert not {" ", "/", ">", "="} & set(path.name)


def test_frames_files_keep_their_names():
    # a resumed run finds the frames an earlier run wrote: these names must not move
    assert named_frames_path(Path("o"), "v1", "oracle A->B") == Path("o/frames/v1__oracle_A-B.npz")
    assert named_frames_path(Path("o"), "RL gamma_1 (100 frames)") == Path("o/frames/RL_gamma_1_(100_frames).npz")
    assert frames_path(Path("o"), "where2comm", "threshold=0.3").name.startswith("where2comm__")
    assert frames_path(Path("o"), "a", "x") != frames_path(Path("o"), "a", "y")


def front_reference(x, y) -> list:
    """Plain loop: the points no other point beats (no other has x <= and y >, or x < and y >=), by x."""
    keep = []
    for k in range(len(x)):
        beaten = any((x[j] <= x[k] and y[j] > y[k]) or (x[j] < x[k] and y[j] >= y[k]) for j in range(len(x)))
        if not beaten:
            keep.append(k)
    return sorted(keep, key=lambda k: (x[k], -y[k]))


def test_the_front_keeps_the_points_nothing_beats():
    x, y = np.array([1.0, 2.0, 3.0, 2.5, 0.5]), np.array([0.2, 0.5, 0.4, 0.6, 0.1])
    assert pareto_front(x, y).tolist() == [4, 0, 1, 3] == front_reference(x, y)


@given(st.lists(st.tuples(st.integers(0, 20), st.integers(0, 20)), min_size=1, max_size=12, unique=True))
@settings(max_examples=200, deadline=None)
def test_the_front_matches_its_plain_loop(points):
    x, y = (np.array(v, dtype=float) for v in zip(*points))
    assert pareto_front(x, y).tolist() == front_reference(x, y)


def test_the_ap_within_a_budget_reads_the_sweep_in_log_bytes():
    sweep = [(1000.0, 0.5), (10_000.0, 0.7), (100_000.0, 0.6)]
    assert ap_at_bytes(sweep, 1000.0) == 0.5 and ap_at_bytes(sweep, 999.0) is None
    assert abs(ap_at_bytes(sweep, 10**3.5) - 0.6) < 1e-12
