import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import SMALL

import baselines
import hydracollab_env as hc
from agents import checkpoint as ckpt
from agents.csa_gate import (
    CSAGate,
    GateConfig,
    example_inputs,
    flops_per_frame,
    link_features,
    mask_logits,
    parameter_count,
    top_k_choice,
)
from agents.policy import CSAGatePolicy
from hydracollab_env.decision.options import OPTION_SETS, option_names
from hydracollab_env.evaluation import evaluate

ROOT = Path(__file__).resolve().parents[2]
CFG = GateConfig(3, 4, 32, 128)


def test_gate_shapes_and_masking_of_dead_peers_and_missing_sensors():
    torch.manual_seed(0)
    gate = CSAGate(CFG)
    own, peers, mask, avail = example_inputs(CFG, 6)
    mask[:, 1] = 0  # slot 1 out of range
    avail = avail.reshape(6, 5, 3)
    avail[:, 3, 1:] = 0  # slot 2 (row 3) has lidar only
    logits = gate(own, peers, mask, avail.reshape(6, 15))
    assert logits.shape == (6, 4, 4)
    probs = torch.softmax(logits, -1)
    assert torch.all(probs[:, 1, :3] < 1e-12) and torch.allclose(probs[:, 1, 3], torch.ones(6))
    assert torch.all(probs[:, 2, 1:3] < 1e-12)
    for k in (1, 2, 4):
        pick = top_k_choice(logits, k)
        n = pick.sum(-1)
        assert torch.all(n[:, 0] == k) and torch.all(n[:, 3] == k)  # exactly k for a full live peer
        assert torch.all(n[:, 1] == 1) and torch.all(pick[:, 1, 3])  # a dead peer: "nothing" only
        assert not pick[:, 2, 1:3].any() and torch.all(n[:, 2] == min(k, 2))  # never a missing sensor


def test_garbage_behind_masks_never_changes_the_decision():
    gate = CSAGate(CFG)
    own, peers, mask, avail = example_inputs(CFG, 2)
    mask[:, 2] = 0
    a = gate(own, peers, mask, avail)
    peers2 = peers.clone()
    peers2[:, 2] = 123.0  # a dead slot's maps are garbage
    b = gate(own, peers2, mask, avail)
    assert torch.allclose(torch.softmax(a, -1), torch.softmax(b, -1), atol=1e-6)


def test_parameter_count_and_flops_are_reported():
    gate = CSAGate(CFG)
    assert 1_000 < parameter_count(gate) < 100_000
    assert flops_per_frame(gate, 5) > 1e6


@pytest.fixture()
def saved(tmp_path):
    torch.manual_seed(1)
    gate = CSAGate(CFG)
    path = tmp_path / "g.pt"
    ckpt.save(path, gate, {"command": "test", "seed": 1, "scenario": "v2xr"})
    return gate, path


def test_checkpoint_round_trip_gives_identical_actions(saved):
    gate, path = saved
    env = hc.parallel_env("v2xr", **SMALL)
    obs, _ = env.reset(seed=0)
    a = CSAGatePolicy(model=gate).act(obs)
    b = baselines.make_for(env, "csa_gate", checkpoint=str(path)).act(obs)
    for k in a:
        assert np.array_equal(a[k]["request"], b[k]["request"]) and np.array_equal(a[k]["regions"], b[k]["regions"])
        assert env.action_space(k).contains(b[k])
    assert json.loads(path.with_suffix(".json").read_text())["seed"] == 1


def test_missing_truncated_mismatched_and_malicious_checkpoints_are_refused(saved, tmp_path):
    gate, path = saved
    with pytest.raises(ckpt.CheckpointError, match="no such file"):
        ckpt.load(tmp_path / "nope.pt")
    cut = tmp_path / "cut.pt"
    cut.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ckpt.CheckpointError, match="truncated"):
        ckpt.load(cut)
    with pytest.raises(ckpt.CheckpointError, match="n_types"):
        ckpt.load(path, {"n_types": 5})

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    evil = tmp_path / "evil.pt"
    torch.save({"format": "hydracollab-csa-gate", "version": 1, "x": Evil()}, evil)
    with pytest.raises(ckpt.CheckpointError, match="unreadable"):
        ckpt.load(evil)
    # issue 35 item 21: a text file as a checkpoint raised a raw IndexError from the unpickler
    text = tmp_path / "passwd.pt"
    text.write_text("root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n")
    with pytest.raises(ckpt.CheckpointError, match="unreadable"):
        ckpt.load(text)


@pytest.mark.slow
def test_tiny_training_run_writes_a_checkpoint_that_loads_evaluates_and_resumes(tmp_path):
    out = tmp_path / "run"
    base = [
        sys.executable,
        "scripts/train.py",
        "--total-frames",
        "20",
        "--frames-per-batch",
        "10",
        "--num-envs",
        "2",
        "--max-cycles",
        "5",
        "--bank-episodes",
        "2",
        "--eval-every",
        "1",
        "--eval-episodes",
        "1",
        "--out",
        str(out),
        "--ship",
        str(tmp_path / "ship"),
    ]
    subprocess.run(base, cwd=ROOT, check=True, capture_output=True, timeout=600)
    rows = (out / "gamma_1" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 3 and "loss/objective" in rows[0] and "eval/ap@0.7" in rows[0]
    shipped = tmp_path / "ship" / "gamma_1.pt"
    model, meta = ckpt.load(shipped, {"n_types": 3, "n_peers": 4})
    assert meta["train_frames"] == 20 and "command" in meta and 0 <= meta["test"]["eval/ap@0.7"] <= 1
    env = hc.parallel_env(
        "v2xr", scene={"split": "test", "bank_episodes": {"train": 2, "test": 2}}, episode={"max_cycles": 5}
    )
    r = evaluate(env, CSAGatePolicy(model=model), 1)
    assert 0 <= r.ap[0.7] <= 1
    # resume to 30 frames: one more iteration, no duplicated row
    subprocess.run(base[:3] + ["30"] + base[4:] + ["--resume"], cwd=ROOT, check=True, capture_output=True, timeout=600)
    rows = (out / "gamma_1" / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3"]
    # issue 23: a resume that would change what is learned is refused, naming the argument and both values
    other = subprocess.run(
        base[:3] + ["40"] + base[4:] + ["--resume", "--channel", "shared"], cwd=ROOT, capture_output=True, text=True
    )
    assert other.returncode != 0 and "--channel 'independent', now 'shared'" in other.stderr
    state = out / "gamma_1" / "state.pt"
    blob = torch.load(state, weights_only=True)
    for it, frames in ((-5, 10**12), (3, 10**12), (10**9, 0)):  # issue 35 item 20: 10^9 iterations of 0 frames
        torch.save({**blob, "iteration": it, "frames": frames}, state)
        bad = subprocess.run(base[:3] + ["40"] + base[4:] + ["--resume"], cwd=ROOT, capture_output=True, text=True)
        assert bad.returncode != 0 and "impossible" in bad.stderr, bad.stderr[-500:]
    # issue 35 item 20: a state without the arguments it was trained with, or with NaN weights, is refused
    weights = {k: v.clone() for k, v in blob["state_dict"].items()}
    next(iter(weights.values()))[0] = float("nan")
    for broken, says in (({k: v for k, v in blob.items() if k != "args"}, "no record of the arguments"),
                         ({**blob, "state_dict": weights}, "NaN or inf")):  # fmt: skip
        torch.save(broken, state)
        bad = subprocess.run(base[:3] + ["40"] + base[4:] + ["--resume"], cwd=ROOT, capture_output=True, text=True)
        assert bad.returncode != 0 and says in bad.stderr, bad.stderr[-500:]
    assert ckpt.load(shipped)[1]["train_frames"] == 30  # the refused runs shipped nothing


@pytest.mark.claims  # a byte-identity run
def test_regression_a_killed_and_resumed_training_run_is_the_run_it_resumes(tmp_path):
    import csv
    import signal
    import time

    def command(out, *extra):
        return [sys.executable, "scripts/train.py", "--total-frames", "120", "--frames-per-batch", "10"] + [
            "--num-envs", "2", "--max-cycles", "7", "--bank-episodes", "2", "--eval-every", "4",
            "--eval-episodes", "1", "--final-episodes", "1", "--out", str(out), *extra,
        ]  # fmt: skip

    def rows(out):
        with (out / "gamma_1" / "metrics.csv").open() as f:
            return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in csv.DictReader(f)]

    subprocess.run(command(tmp_path / "whole"), cwd=ROOT, check=True, capture_output=True, timeout=600)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(command(killed), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = killed / "gamma_1" / "metrics.csv"
    while proc.poll() is None and (not metrics.exists() or len(metrics.read_text().splitlines()) < 4):
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert len(rows(killed)) < 12
    subprocess.run(command(killed, "--resume"), cwd=ROOT, check=True, capture_output=True, timeout=600)
    assert rows(killed) == rows(tmp_path / "whole")  # every metric of every iteration, evaluations included
    a = ckpt.load_blob(tmp_path / "whole" / "gamma_1" / "gate.pt")["state_dict"]
    b = ckpt.load_blob(killed / "gamma_1" / "gate.pt")["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert not [p.name for p in (killed / "gamma_1").iterdir() if ".tmp" in p.name]


@pytest.mark.slow
def test_train_help_lists_every_argument():
    out = subprocess.run(
        [sys.executable, "scripts/train.py", "--help"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout
    for flag in ("--gamma", "--total-frames", "--critic", "--resume", "--threshold", "--ship"):
        assert flag in out


@pytest.mark.parametrize(
    "cfg",
    [
        CFG,
        GateConfig(5, 4, 32, 32, top_k=4),
        GateConfig(3, 1, 128, 128),
        GateConfig(3, 2, 30, 60),
        GateConfig(3, 4, 32, 64, options="modes", link=True),
        GateConfig(3, 2, 30, 60, options="modes", link=True),
        GateConfig(3, 4, 32, 64, sensor_info=6),
        GateConfig(3, 2, 32, 64, options="modes", link=True, sensor_info=6),
    ],
)
def test_fast_forward_equals_the_paper_structured_reference_values_and_gradients(cfg):
    torch.manual_seed(3)
    gate = CSAGate(cfg)
    own, peers, mask, avail, *link = example_inputs(cfg, 5)
    mask[:, 0] = 0  # a dead slot everywhere
    mask[2] = 0  # an ego alone
    avail = avail.reshape(5, cfg.n_peers + 1, cfg.n_types)
    avail[1, -1, :-1] = 0  # a peer with one type
    avail = avail.reshape(5, -1)
    ref = gate.forward_reference(own, peers, mask, avail, *link)
    fast = gate(own, peers, mask, avail, *link)
    assert ref.shape == (5, cfg.n_peers, cfg.n_options)
    allowed = ref > -1e8
    assert torch.equal(allowed, fast > -1e8)
    assert torch.allclose(fast[allowed], ref[allowed], atol=1e-5, rtol=0)
    grads = []
    for f in (gate.forward_reference, gate.forward):
        gate.zero_grad()
        (f(own, peers, mask, avail, *link).masked_fill(~allowed, 0.0) ** 2).sum().backward()
        grads.append([p.grad.clone() for p in gate.parameters()])
    for a, b in zip(*grads):
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)


def test_fast_forward_equals_the_reference_on_a_shipped_gate_and_a_real_observation():
    env = hc.parallel_env("v2xr", **SMALL)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    policy = baselines.make_for(env, "csa_gate")
    from agents.policy import batch_observations

    x = batch_observations(obs, env.possible_agents)
    with torch.no_grad():
        ref, fast = policy.model.forward_reference(*x), policy.model(*x)
    allowed = ref > -1e8
    assert torch.equal(allowed, fast > -1e8)
    assert torch.allclose(fast[allowed], ref[allowed], atol=1e-5, rtol=0)


def test_regression_a_gate_of_another_preset_is_refused_at_make_for_naming_the_scenario():
    env = hc.parallel_env("v2xr", **SMALL)
    with pytest.raises(ckpt.CheckpointError, match="made for n_peers = 1, this env has 4"):
        baselines.make_for(env, "csa_gate", checkpoint="checkpoints/v2x_radar/gamma_1.pt")
    with pytest.raises(ckpt.CheckpointError, match="scenario 'uav'"):
        baselines.make("csa_gate", checkpoint="checkpoints/uav/gamma_1.pt")  # plain make: for v2xr unless told
    # the same grid and slots, another preset's name: the scenario itself is checked
    cfg = hc.make_config("v2x_radar")
    v2xr_env = hc.parallel_env("v2xr", **SMALL)
    with pytest.raises(ckpt.CheckpointError, match="scenario 'v2xr', this env is 'v2x_radar'"):
        baselines.make("csa_gate", checkpoint="checkpoints/v2xr/gamma_1.pt", scenario=cfg.scenario)
    assert baselines.make_for(v2xr_env, "csa_gate").meta["scenario"] == "v2xr"


@pytest.mark.parametrize("field, value", [("n_peers", 3), ("height", 64), ("width", 64), ("top_k", 2)])
def test_regression_a_gate_whose_config_does_not_fit_the_env_is_refused_naming_the_field(tmp_path, field, value):
    env = hc.parallel_env("v2xr", **SMALL)
    cfg = {**CFG.to_dict(), field: value}
    path = tmp_path / "lying.pt"
    ckpt.save(path, CSAGate(GateConfig(**cfg)), {"command": "test", "seed": 0, "scenario": "v2xr"})
    with pytest.raises(ckpt.CheckpointError, match=field):
        baselines.make_for(env, "csa_gate", checkpoint=str(path))


def test_regression_last_gt_and_env_state_cannot_be_edited_into_the_memo(small_overrides):
    env = hc.parallel_env("v2xr", **small_overrides)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    silent = baselines.make_for(env, "no_comm")
    _, rew, *_ = env.step(silent.act(obs))
    for gt in env.last_gt.values():
        with pytest.raises(ValueError, match="read-only"):
            gt[:] = 0.0
    obs, _ = env.reset(seed=0, options={"episode": 0})
    _, again, *_ = env.step(silent.act(obs))
    assert again == rew


def _forged(tmp_path, saved, edit) -> Path:
    """A copy of the saved checkpoint with its blob edited by `edit(blob)`."""
    _, path = saved
    blob = torch.load(path, weights_only=True)
    edit(blob)
    out = tmp_path / "forged.pt"
    torch.save(blob, out)
    return out


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda b: b.update(gate_config=json.dumps({**json.loads(b["gate_config"]), "channels": 10**7})), "channels"),
        (lambda b: b.update(gate_config=json.dumps({**json.loads(b["gate_config"]), "heads": 5})), "heads"),
        (lambda b: b.update(gate_config=json.dumps({**json.loads(b["gate_config"]), "depth": 3})), "unknown keys"),
        (lambda b: b.update(gate_config="{not json"), "not JSON"),
        (lambda b: b.pop("meta"), "meta is missing"),
        (lambda b: b["state_dict"].__setitem__("attention.in_proj_bias", torch.full((72,), float("nan"))), "NaN"),
        (lambda b: b["state_dict"].__setitem__("attention.in_proj_bias", torch.zeros(5)), "shape"),
        # issue 23: complex, integer, half and sparse weights; a meta threshold that is no lambda; deep JSON
        (
            lambda b: b["state_dict"].__setitem__("attention.in_proj_bias", torch.zeros(72, dtype=torch.complex64)),
            "dense",
        ),
        (lambda b: b["state_dict"].__setitem__("attention.in_proj_bias", torch.zeros(72, dtype=torch.int64)), "dense"),
        (
            lambda b: b["state_dict"].__setitem__("attention.in_proj_bias", torch.zeros(72, dtype=torch.float16)),
            "dense",
        ),
        (lambda b: b["state_dict"].__setitem__("attention.in_proj_bias", torch.zeros(72).to_sparse()), "dense"),
        (lambda b: b.update(meta=json.dumps({**json.loads(b["meta"]), "threshold": float("nan")})), "threshold"),
        (lambda b: b.update(meta=json.dumps({**json.loads(b["meta"]), "threshold": -5})), "threshold"),
        (lambda b: b.update(meta=json.dumps({**json.loads(b["meta"]), "threshold": 1e300})), "threshold"),
        (lambda b: b.update(meta=json.dumps({**json.loads(b["meta"]), "threshold": "abc"})), "threshold"),
        (lambda b: b.update(meta="[" * 100_000 + "]" * 100_000), "not JSON"),
        (lambda b: b.update(gate_config="[" * 100_000 + "]" * 100_000), "not JSON"),
        (lambda b: b["state_dict"]["attention.in_proj_bias"].add_(1e-3), "content hash in the file"),
    ],
)
def test_regression_a_malformed_checkpoint_is_a_checkpoint_error_before_anything_big_is_built(
    tmp_path, saved, edit, message
):
    path = _forged(tmp_path, saved, edit)
    with pytest.raises(ckpt.CheckpointError, match=message):
        ckpt.load(path)


def test_regression_flipped_bytes_in_a_checkpoint_are_caught_by_the_sidecars_content_hash(tmp_path, saved):
    # issue 23: 20 random byte flips in a .pt loaded with 6 weight tensors changed
    gate, path = saved
    side = json.loads(path.with_suffix(".json").read_text())
    assert side["weights_sha256"] == ckpt.weights_digest(gate.state_dict())
    blob = torch.load(path, weights_only=True)
    blob.pop("weights_sha256")  # a file without its own hash (version 2 has none): the sidecar's still holds
    blob["version"] = 2
    blob["state_dict"]["attention.in_proj_bias"][:3] += 0.5
    out = tmp_path / "flipped.pt"
    torch.save(blob, out)
    out.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    with pytest.raises(ckpt.CheckpointError, match="content hash in its sidecar"):
        ckpt.load(out)
    out.with_suffix(".json").unlink()
    ckpt.load(out)  # a version-2 file (the paper's gates) has no hash of its own: nothing to check against
    blob["version"] = 3
    torch.save(blob, out)
    with pytest.raises(ckpt.CheckpointError, match="no weights_sha256"):
        ckpt.load(out)  # version 3 always records its hash: deleting it is an alteration (issue 35 item 8)


def test_regression_a_checkpoints_hash_cannot_be_skipped_and_its_sidecar_is_its_own(tmp_path, saved, monkeypatch):
    """Issue 35 item 8: a null or non-JSON sidecar hash skipped the check; a link's sidecar was looked up
    next to the link, not its target; and a user's ./checkpoints/v2xr/gamma_1.pt without a sidecar was
    checked against the shipped gamma_1.json and refused."""
    gate, path = saved
    side = path.with_suffix(".json")
    record = json.loads(side.read_text())
    for bad in (None, "abc", 12):
        side.write_text(json.dumps({**record, "weights_sha256": bad}))
        with pytest.raises(ckpt.CheckpointError, match="not a sha256"):
            ckpt.load(path)
    side.write_text(json.dumps(record))
    elsewhere = tmp_path / "links"
    elsewhere.mkdir()
    (elsewhere / "g.pt").symlink_to(path)
    assert ckpt.sidecar(elsewhere / "g.pt") == record  # the target's sidecar
    mine = tmp_path / "checkpoints" / "v2xr" / "gamma_1.pt"
    mine.parent.mkdir(parents=True)
    ckpt.save(mine, gate, {"command": "mine", "seed": 3, "scenario": "v2xr"})
    mine.with_suffix(".json").unlink()
    monkeypatch.chdir(tmp_path)
    model, meta = ckpt.load("checkpoints/v2xr/gamma_1.pt")  # the user's file, not the shipped gate
    assert meta["command"] == "mine" and ckpt.sidecar("checkpoints/v2xr/gamma_1.pt") is None


def test_a_csa_gate_threshold_that_is_no_lambda_is_refused_by_name(saved):
    gate, _ = saved
    for bad in ("abc", float("nan"), -0.1, 2.0):
        with pytest.raises(ValueError, match="csa_gate threshold"):
            CSAGatePolicy(model=gate, threshold=bad)


def test_a_modes_gate_allows_each_option_only_where_it_can_be_served_and_reads_the_link():
    cfg = GateConfig(3, 4, 32, 64, options="modes", link=True)
    torch.manual_seed(0)
    gate = CSAGate(cfg)
    own, peers, mask, avail, link = example_inputs(cfg, 2)
    mask[0, 1] = 0  # a dead slot: nothing only
    avail = avail.reshape(2, 5, 3)
    avail[0, 3, 1:] = 0  # slot 2 carries lidar only
    avail = avail.reshape(2, -1)
    allowed = gate(own, peers, mask, avail, link)[0] > -1e8  # (P, 8): 3 adaptive, 3 dense, late, nothing
    assert allowed[1].tolist() == [False] * 7 + [True]
    assert allowed[2].tolist() == [True, False, False, True, False, False, True, True]
    assert allowed[0].all()
    with pytest.raises(ValueError, match="link features"):
        gate(own, peers, mask, avail)
    # the link features move the logits: a loaded channel, an old message, a tight budget
    busy = link_features(mask, torch.full((2, 1), 0.1), torch.full((2, 1), 1.0), torch.full((2, 4), 0.02))
    assert not torch.allclose(gate(own, peers, mask, avail, link), gate(own, peers, mask, avail, busy))
    assert torch.equal(busy[0, 1], torch.zeros(3)) and torch.allclose(
        busy[1, 0], torch.tensor([1.0, 0.2, 0.1])
    )  # age 2 frames: 0.2
    with pytest.raises(ValueError, match="top_k"):
        GateConfig(3, 4, 32, 64, options="modes", top_k=2).validate()


@pytest.mark.parametrize("option_set", OPTION_SETS)
def test_mask_logits_allows_an_option_iff_its_slot_is_live_and_carries_every_type_it_asks(option_set):
    types = ("t0", "t1", "t2")
    names = option_names(option_set, types)
    g = torch.Generator().manual_seed(3)
    b, p = 4, 3
    live = torch.rand(b, p, generator=g) > 0.3
    avail = torch.rand(b, p + 1, 3, generator=g) > 0.4
    out = mask_logits(torch.zeros(b, p, len(names)), live.float(), avail.reshape(b, -1).float(), 3, option_set)
    for i in range(b):
        for j in range(p):
            for o, name in enumerate(names):  # the reference: the types named in the option's name
                asks = [] if name in ("late", "nothing") else name.split(":")[-1].split("&")
                carried = all(bool(avail[i, j + 1, types.index(t)]) for t in asks)
                ok = name == "nothing" or (bool(live[i, j]) and carried)
                assert (out[i, j, o] > -1e8).item() == ok, (option_set, name, i, j)


def test_a_span_gate_acts_through_the_span_options_and_round_trips(tmp_path):
    from hydracollab_env.decision.options import slot_actions

    env = hc.parallel_env("v2xr", **SMALL, reward={"option_set": "span"})
    obs, _ = env.reset(seed=0)
    torch.manual_seed(1)
    gate = CSAGate(GateConfig.for_env(env, options="span"))
    assert gate.cfg.n_options == 408
    with pytest.raises(ValueError, match="top_k"):
        GateConfig(3, 4, 32, 64, options="span", top_k=2).validate()
    path = tmp_path / "s.pt"
    ckpt.save(path, gate, {"command": "test", "seed": 1, "scenario": "v2xr"})
    policy = baselines.make_for(env, "csa_gate", checkpoint=str(path))
    acts, choices = policy.act(obs), policy.choices(obs)
    for a in env.agents:
        assert choices[a].sum(-1).tolist() == [1] * choices[a].shape[0]
        req, reg = slot_actions(obs[a], choices[a].argmax(-1), "span", policy.threshold)
        live = obs[a]["peer_mask"].astype(bool)
        assert np.array_equal(acts[a]["request"], (req & live[:, None]).reshape(-1).astype(np.int8))
        assert np.array_equal(acts[a]["regions"], reg * live[:, None, None])
    _, rew, *_ = env.step(acts)
    assert all(np.isfinite(r) for r in rew.values())


def test_a_modes_link_gate_round_trips_its_checkpoint_and_acts_through_the_options(tmp_path):
    from hydracollab_env.decision.options import slot_actions

    over = {**SMALL, "channel": {"mode": "shared", "rate_mbps": 3.0, "latency_frames": 1}}
    env = hc.parallel_env("v2xr", **over)
    obs, _ = env.reset(seed=0)
    torch.manual_seed(2)
    gate = CSAGate(GateConfig.for_env(env, options="modes", link=True))
    path = tmp_path / "m.pt"
    ckpt.save(path, gate, {"command": "test", "seed": 2, "scenario": "v2xr"})
    assert torch.load(path, weights_only=True)["version"] == ckpt.VERSION == 3
    policy = baselines.make_for(env, "csa_gate", checkpoint=str(path))
    assert policy.model.cfg.options == "modes" and policy.model.cfg.link
    acts, choices = policy.act(obs), policy.choices(obs)
    for a in env.agents:
        req, reg = slot_actions(obs[a], choices[a].argmax(-1), "modes", policy.threshold)
        live = obs[a]["peer_mask"].astype(bool)
        assert np.array_equal(acts[a]["request"], (req & live[:, None]).reshape(-1).astype(np.int8))
        assert np.array_equal(acts[a]["regions"], reg * live[:, None, None]) and env.action_space(a).contains(acts[a])
    env.step(acts)
    # the paper's gates (format 2) still load, as "types" gates without link inputs
    shipped, _ = ckpt.load("checkpoints/v2xr/gamma_1.pt")
    assert shipped.cfg.options == "types" and not shipped.cfg.link


@pytest.mark.slow
def test_a_sensor_info_gate_reads_its_peers_reports_trains_on_them_and_round_trips(tmp_path):
    """comm.sensor_info: the env's gate shape carries the report's width, the report moves the logits,
    a gate that reads it refuses an env without it, and a tiny training run on it ships a loadable gate."""
    env = hc.parallel_env("v2xr", **SMALL, comm={"sensor_info": True})
    cfg = GateConfig.for_env(env)
    assert cfg.sensor_info == 6 and GateConfig.for_env(hc.parallel_env("v2xr", **SMALL)).sensor_info == 0
    torch.manual_seed(0)
    gate = CSAGate(cfg)
    own, peers, mask, avail, info = example_inputs(cfg, 2)
    assert not torch.allclose(gate(own, peers, mask, avail, info), gate(own, peers, mask, avail, 1 - info))
    with pytest.raises(ValueError, match="per-peer inputs"):
        gate(own, peers, mask, avail)
    obs, _ = env.reset(seed=0)
    policy = CSAGatePolicy(model=gate)
    assert set(policy.act(obs)) == set(obs)
    plain, _ = hc.parallel_env("v2xr", **SMALL).reset(seed=0)
    with pytest.raises(ValueError, match="comm.sensor_info"):
        policy.act(plain)
    out = tmp_path / "run"
    cmd = [sys.executable, "scripts/train.py", "--total-frames", "10", "--frames-per-batch", "10", "--num-envs", "2",
           "--max-cycles", "5", "--bank-episodes", "2", "--eval-episodes", "1", "--final-episodes", "1",
           "--out", str(out), "--set", "comm.sensor_info=true"]  # fmt: skip
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True, timeout=600)
    model, _ = ckpt.load(out / "gamma_1" / "gate.pt")
    assert model.cfg.sensor_info == 6
