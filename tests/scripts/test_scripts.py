import contextlib
import csv
import importlib
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # the slow tier (python -m pytest -m slow): script runs, claims, install

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--max-cycles", "4", "--bank-episodes", "2", "--episodes", "1"]


def main_in_process(script: str, *args: str) -> tuple[int, str]:
    """(exit code, stderr) of `script`'s own main on `args`, run in this process: what ``python script
    *args`` exits with and prints to stderr, without a fresh interpreter's imports (~3 s a script) for a
    usage error; any exception but SystemExit propagates (a traceback fails the test)."""
    if str(ROOT / "scripts") not in sys.path:
        sys.path.insert(0, str(ROOT / "scripts"))
    mod = importlib.import_module(Path(script).stem)
    err, argv = io.StringIO(), sys.argv
    sys.argv = [script, *args]  # argparse's prog, as on the command line
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            mod.main(list(args))
        code = 0
    except SystemExit as exc:
        if isinstance(exc.code, str):  # the interpreter prints a string code and exits 1
            err.write(exc.code + "\n")
        code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    finally:
        sys.argv = argv
    return code, err.getvalue()


def run(*args, timeout=600):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout, check=True
    )


@pytest.mark.parametrize(
    "script",
    [
        "scripts/bench.py",
        "scripts/evaluate.py",
        "scripts/fuzz.py",
        "scripts/headroom_study.py",
        "scripts/link_table.py",
        "scripts/pareto.py",
        "scripts/paper_tables.py",
        "scripts/replay.py",
        "scripts/spec_page.py",
        "scripts/train.py",
        "scripts/transfer_study.py",
        "scripts/credit_study.py",
        "scripts/joint_ceiling.py",
    ],
)
def test_every_script_has_help(script):
    out = run(script, "--help").stdout
    assert "usage" in out
    if script.endswith("replay.py"):  # hardening IV, 22: --dpi is bounded and its cost stated
        assert "(20..300)" in out and "~660 MB" in re.sub(r"\s+", " ", out)


def test_pareto_quick_runs_end_to_end_resumes_and_is_deterministic(tmp_path):
    out = tmp_path / "p"
    pols = "no_comm,where2comm,fixed_gate,hydracollab_rule,oracle"
    run("scripts/pareto.py", "--quick", "--out", str(out), "--policies", pols, *TINY)
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {"policy", "param", "ap@0.3", "ap@0.5", "ap@0.7", "bytes_per_frame", "comm_log2", "frames"} <= set(rows[0])
    assert len(rows) == 1 + 4 + 6 + 4 + 2  # fixed gates: three types on Where2comm's cells, three on the adaptive masks
    assert (out / "pareto.png").stat().st_size > 10_000
    assert "Gate-type ablation" in (out / "tables.md").read_text()
    for r in rows:
        assert 0.0 <= float(r["ap@0.7"]) <= 1.0
    first = (out / "results.csv").read_text()
    # interrupted run: drop the last rows, rerun, get them back exactly once
    lines = first.splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:-3]))
    run("scripts/pareto.py", "--quick", "--out", str(out), "--policies", pols, *TINY)
    assert (out / "results.csv").read_text() == first
    again = tmp_path / "q"
    run("scripts/pareto.py", "--quick", "--out", str(again), "--policies", pols, *TINY)
    assert (again / "results.csv").read_text() == first


def test_evaluate_json_and_demo(tmp_path):
    res = json.loads(
        run(
            "scripts/evaluate.py", "--policy", "fixed_gate", "--param", "type=lidar", "--episodes", "1", "--json"
        ).stdout
    )
    assert res["selection"]["lidar"] == 1.0 and res["frames"] == 50 and 0 <= res["ap@0.7"] <= 1
    gate = json.loads(run("scripts/evaluate.py", "--policy", "csa_gate", "--episodes", "1", "--json").stdout)
    assert gate["params"] == {} and gate["frames"] == 50 and 0 <= gate["ap@0.7"] <= 1  # the preset's default gate
    png = tmp_path / "sub" / "demo.png"
    out = run("-m", "baselines.demo", "--out", str(png)).stdout
    assert "AP@0.7" in out and png.stat().st_size > 10_000


@pytest.mark.claims
def test_bench_json_reports_the_three_rates():
    res = json.loads(run("scripts/bench.py", "--seconds", "0.5", "--batched-envs", "3", "--json").stdout)
    for k in ("replay_steps_per_s", "replay_cold_steps_per_s", "live_steps_per_s", "highway_road_steps_per_s"):
        assert res[k] > 0
    for k in ("batched_steps_per_s", "torchrl_steps_per_s", "pettingzoo_wrapper_steps_per_s", "train_frames_per_s"):
        assert res[k] > 0
    assert 0 < res["option_credit_steps_per_s"] and 0 < res["peer_credit_steps_per_s"]
    assert 0 < res["channel_option_credit_steps_per_s"]
    assert 0 < res["v2_steps_per_s"] and 0 < res["v2_option_credit_steps_per_s"]  # world version 2
    assert 0 < res["gymnasium_options_steps_per_s"]
    assert 0 < res["sb3_ppo_options_steps_per_s"] and 0 < res["sb3_ppo_flatten_steps_per_s"]  # the rl extra in CI
    assert res["batched_envs"] == 3 and 0 < res["batched_rss_mb"] < 64_000
    assert 0 < res["perception_store_mb"] < 100  # the test split's stored perception, beside its bank


@pytest.mark.claims
def test_bench_agent_sweep_reports_the_cost_per_agent_frame_at_every_crowd_size():
    res = json.loads(run("scripts/bench.py", "--agent-sweep", "--seconds", "0.2", "--json").stdout)
    assert res["scenario"] == "v2xr_dense" and res["agents"] == [5, 8, 16, 32] and res["max_peers"] == 6
    for key in ("cold", "option_credit"):
        ms, ratio = res[f"{key}_ms_per_agent_frame"], res[f"{key}_ratio_to_5"]
        assert len(ms) == 4 and all(m > 0 for m in ms)
        assert ratio[0] == 1.0 and np.allclose(ratio, np.array(ms) / ms[0])
        assert 0 < res[f"{key}_rss_mb_at_32"] < 64_000


def test_paper_tables_writes_every_table_resumes_and_refuses_another_run(tmp_path):
    out = tmp_path / "t"
    args = [
        "scripts/paper_tables.py",
        "--quick",
        "--out",
        str(out),
        "--presets",
        "v2x_radar",
        "--max-cycles",
        "2",
        "--bank-episodes",
        "1",
        "--episodes",
        "1",
    ]
    run(*args)
    text = (out / "tables.md").read_text()
    for title in (
        "Claims: v2x_radar",
        "Table II: v2x_radar",
        "Table IV: v2x_radar",
        "Table V: v2x_radar",
        "Gate types",
        "What the gate chose: v2x_radar",
        "Fig. 6",
        "Gate computation",
    ):
        assert title in text
    assert (out / "lambda_v2x_radar.png").stat().st_size > 10_000
    rows = list(csv.DictReader((out / "rows.csv").open()))
    tables = {r["table"] for r in rows}
    assert {"methods", "ablation", "gate_type", "lambda", "hetero"} <= tables
    hetero = [r for r in rows if r["table"] == "hetero"]
    assert {r["setting"] for r in hetero} >= {"all full", "cav_0 lidar-only", "rsu_0 radar-only"}
    for r in rows:
        assert 0.0 <= float(r["headline"]) <= 1.0 and float(r["bytes_per_frame"]) >= 0.0
    first = (out / "rows.csv").read_text()
    lines = first.splitlines(keepends=True)
    (out / "rows.csv").write_text("".join(lines[:-4]))  # an interrupted run
    run(*args)
    assert (out / "rows.csv").read_text() == first
    with pytest.raises(subprocess.CalledProcessError) as err:
        run(*[a if a != "1" else "2" for a in args])
    assert "another run" in err.value.stderr


def test_the_front_claim_reads_the_sweep_linearly_in_ap_over_log_bytes_at_and_below_the_budget():
    sys.path.insert(0, str(ROOT / "scripts"))
    from paper_tables import ap_at_bytes

    sweep = [(1000.0, 0.5), (10_000.0, 0.7), (100_000.0, 0.6)]
    assert ap_at_bytes(sweep, 1000.0) == 0.5
    assert abs(ap_at_bytes(sweep, 10**3.5) - 0.6) < 1e-12  # half way in log-bytes
    assert ap_at_bytes(sweep, 50_000.0) == 0.7  # the best point within the budget, not the falling edge
    assert ap_at_bytes(sweep, 999.0) is None  # every point costs more: the claim cannot be read
    assert ap_at_bytes([(0.0, 0.3), (2000.0, 0.5)], 1000.0) == 0.3  # no log-interpolation from 0 bytes


def test_gate_figure_draws_maps_choices_and_fused_results(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    from conftest import SMALL
    from paper_tables import gate_figure

    import hydracollab_env as hc

    env = hc.parallel_env("v2xr", **SMALL)
    gate_figure(env, "v2xr", tmp_path / "gate.png", episode=0, frame=5)
    assert (tmp_path / "gate.png").stat().st_size > 20_000


def test_pareto_on_a_shared_channel_sweeps_every_rate_and_matches_independent_links_when_nothing_binds(tmp_path):
    sweep = ["--max-cycles", "3", "--bank-episodes", "2", "--episodes", "1"]
    sweep += ["--policies", "no_comm,fixed_gate,where2comm,hydracollab_rule"]
    run("scripts/pareto.py", *sweep, "--out", str(tmp_path / "links"))
    run("scripts/pareto.py", *sweep, "--out", str(tmp_path / "air"), "--channel", "shared", "--rate-mbps", "0.3", "27")
    links = list(csv.DictReader((tmp_path / "links" / "results.csv").open()))
    for rate in ("0.3", "27"):
        rows = list(csv.DictReader((tmp_path / "air" / f"rate_{rate}" / "results.csv").open()))
        assert [(r["policy"], r["param"]) for r in rows] == [(r["policy"], r["param"]) for r in links]
        cap = float(rate) * 1e6 * 0.1 / 8
        assert all(0 <= float(r["air_bytes_per_frame"]) <= cap + 1e-6 for r in rows)
        if rate == "27":  # nothing binds at 27 Mbps: the independent numbers, plus what went on the air
            for a, b in zip(rows, links):
                assert all(a[k] == b[k] for k in b)
        assert "air bytes/frame" in (tmp_path / "air" / f"rate_{rate}" / "tables.md").read_text()
    tight = list(csv.DictReader((tmp_path / "air" / "rate_0.3" / "results.csv").open()))
    w2c = [r for r in tight if r["policy"] == "where2comm"]
    assert any(
        float(r["bytes_per_frame"]) < float(b["bytes_per_frame"])
        for r, b in zip(w2c, [x for x in links if x["policy"] == "where2comm"])
    )
    summary = list(csv.DictReader((tmp_path / "air" / "rates.csv").open()))
    assert len(summary) == 2 * len(links) and {r["rate_mbps"] for r in summary} == {"0.3", "27"}
    assert (tmp_path / "air" / "ap_vs_rate.png").stat().st_size > 10_000


def test_pareto_with_link_effects_records_them_and_sweeps_the_channel_rule_only_on_a_shared_channel(tmp_path):
    sweep = ["--max-cycles", "3", "--bank-episodes", "2", "--episodes", "1"]
    sweep += ["--policies", "fixed_gate,channel_where2comm"]
    run("scripts/pareto.py", *sweep, "--out", str(tmp_path / "exact"))
    run("scripts/pareto.py", *sweep, "--out", str(tmp_path / "late"), "--latency-frames", "1", "--loss", "0.9")
    exact = list(csv.DictReader((tmp_path / "exact" / "results.csv").open()))
    late = list(csv.DictReader((tmp_path / "late" / "results.csv").open()))
    assert {r["policy"] for r in late} == {"fixed_gate"}  # channel_where2comm: shared channels only
    assert [(r["policy"], r["param"]) for r in late] == [(r["policy"], r["param"]) for r in exact]
    assert json.loads((tmp_path / "late" / "run.json").read_text())["channel"] == {"loss": 0.9, "latency_frames": 1}
    assert "latency frames 1" in (tmp_path / "late" / "tables.md").read_text().splitlines()[0]
    assert any(float(a["bytes_per_frame"]) < float(b["bytes_per_frame"]) for a, b in zip(late, exact))  # lost
    run("scripts/pareto.py", *sweep, "--out", str(tmp_path / "air"), "--channel", "shared", "--rate-mbps", "1")
    air = list(csv.DictReader((tmp_path / "air" / "rate_1" / "results.csv").open()))
    assert {r["policy"] for r in air} == {"fixed_gate", "channel_where2comm"}


def test_an_unreachable_ray_address_is_a_quick_named_error():
    # issue 23: --ray 127.0.0.1:1 hung on Ray's own connect retries
    import time

    sys.path.insert(0, str(ROOT / "scripts"))
    from task_runner import check_reachable

    t0 = time.perf_counter()
    with pytest.raises(SystemExit, match="--ray 127.0.0.1:1: no Ray cluster answers there"):
        check_reachable("127.0.0.1:1", timeout_s=2.0)
    assert time.perf_counter() - t0 < 10
    with pytest.raises(SystemExit, match="--ray ray://127.0.0.1:1: no Ray cluster answers there"):
        check_reachable("ray://127.0.0.1:1", timeout_s=2.0)
    check_reachable("auto")  # left to Ray


@pytest.mark.parametrize("script", ["scripts/pareto.py", "scripts/train.py", "scripts/paper_tables.py"])
@pytest.mark.parametrize("address", ["localhost", "ray://127.0.0.1", "host:99999", ":6379", "local:"])
def test_regression_a_malformed_ray_address_is_a_usage_error_naming_the_forms(script, address, tmp_path):
    """Issue 35 item 22: --ray localhost and ray://127.0.0.1:1 gave raw errors from Ray."""
    code, err = main_in_process(script, "--ray", address, "--out", str(tmp_path / "o"))
    assert code == 2, err[-1500:]
    assert "expected local, auto, HOST:PORT or ray://HOST:PORT" in err and repr(address) in err
    assert not (tmp_path / "o").exists()


def test_regression_every_table_v_gate_type_and_conditions_job_runs_at_the_gates_lambda():
    # the conditions jobs once took the last swept lambda (0.8) from a loop variable of the same name
    sys.path.insert(0, str(ROOT / "scripts"))
    from paper_tables import gate_lambda, jobs_of

    for quick in (True, False):
        for job in jobs_of(["v2xr", "v2x_radar"], quick):
            if job.table in ("ablation", "gate_type", "conditions") and "threshold" in job.params:
                assert job.params["threshold"] == gate_lambda(job.preset), job
    assert any(j.table == "conditions" for j in jobs_of(["v2xr"], True))


@pytest.mark.parametrize(
    "script, extra",
    [
        ("scripts/bench.py", []),
        ("scripts/evaluate.py", ["--policy", "no_comm"]),
        ("scripts/fuzz.py", []),
        ("scripts/link_table.py", []),
        ("scripts/pareto.py", []),
        ("scripts/paper_tables.py", []),
        ("scripts/train.py", []),
    ],
)
def test_every_script_refuses_a_bad_set_by_key_before_any_work(script, extra):
    for bad, named in (("scene.wether=fog", "scene.wether"), ("channel.mode=radio", "channel.mode"), ("fog", "fog")):
        code, err = main_in_process(script, *extra, "--set", bad)
        assert code == 2 and named in err, (bad, err[-400:])


def test_evaluate_set_reaches_the_config():
    base = ["scripts/evaluate.py", "--policy", "fixed_gate", "--param", "type=lidar", "--episodes", "1", "--json"]
    clear = json.loads(run(*base, "--set", "scene.weather=clear").stdout)
    fog = json.loads(run(*base, "--set", "scene.weather=fog", "--set", "comm.budget_bytes=20000").stdout)
    assert fog["set"] == ["scene.weather=fog", "comm.budget_bytes=20000"]
    assert fog["ap@0.7"] < clear["ap@0.7"]  # fog shortens the lidar's reach (sensors.py)
    assert fog["bytes_per_frame"] <= 20000 < clear["bytes_per_frame"]


def test_link_table_runs_every_setting_resumes_and_keeps_exact_links_uncompensated(tmp_path):
    out = tmp_path / "link"
    tiny = ["--episodes", "1", "--set", "episode.max_cycles=4", "--set", 'scene.bank_episodes={"train": 2, "test": 2}']
    args = ["scripts/link_table.py", "--out", str(out), "--policies", "no_comm,late_only", *tiny]
    run(*args)
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 2 * (2 + 3 * 3)  # exact and pose once, three aged settings under three compensations
    assert {r["compensation"] for r in rows if r["latency_frames"] == "0"} == {"-"}
    assert all(0.0 <= float(r[k]) <= 1.0 for r in rows for k in ("ap@0.3", "ap@0.5", "ap@0.7"))
    no_comm = {r["ap@0.5"] for r in rows if r["policy"] == "no_comm"}
    assert len(no_comm) == 1  # nothing sent: no link effect reaches it
    assert (out / "link.png").stat().st_size > 10_000 and "AP@0.5" in (out / "tables.md").read_text()
    first = (out / "results.csv").read_text()
    lines = first.splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:-4]))
    run(*args)
    assert (out / "results.csv").read_text() == first


def test_a_learned_gate_is_read_against_each_rules_pareto_front_in_log_bytes():
    sys.path.insert(0, str(ROOT / "scripts"))
    import pareto
    from pareto import front_margins, front_table

    def row(policy, b, ap, param="-"):
        return {"policy": policy, "param": param, "bytes_per_frame": str(b), "ap@0.7": str(ap)}

    rows = [row("where2comm", 1000, 0.4), row("where2comm", 100_000, 0.6), row("hydracollab_rule", 5000, 0.5)]
    rows += [row("fixed_gate", 1000, 0.3), row("fixed_gate", 2000, 0.1), row("fixed_gate", 100_000, 0.7)]
    rows += [row("csa_gate", 10_000, 0.55, "checkpoint=a"), row("csa_gate", 500, 0.2, "checkpoint=b")]
    (a, fa), (b, fb) = front_margins(rows, "ap@0.7")
    assert abs(fa["where2comm"] - 0.5) < 1e-12  # half way in log-bytes
    assert fa["hydracollab_rule"] == 0.5  # the best the rule reaches within the gate's bytes
    assert abs(fa["fixed_gate"] - 0.5) < 1e-12  # the dominated (2000, 0.1) point is off the front
    assert fb == dict.fromkeys(pareto.RULE_FRONTS) and "where2comm_late" in fb  # no front reaches 500 bytes
    lines = front_table(rows, "ap@0.7")
    assert any("checkpoint=a" in line and "+0.050" in line and line.endswith("| yes |") for line in lines)


def test_a_front_margins_interval_and_verdict_follow_each_draws_points():
    """Every row's AP shifts by the same amount in each draw: the margins' intervals are their point
    values, and the verdict reads them against the front tolerance."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from pareto import front_table

    from hydracollab_env.bootstrap import PairedBootstrap

    def row(policy, b, ap, param="-"):
        return {"policy": policy, "param": param, "bytes_per_frame": str(b), "ap@0.7": str(ap)}

    rows = [row("where2comm", 1000, 0.4), row("where2comm", 100_000, 0.6), row("hydracollab_rule", 5000, 0.5)]
    rows += [row("fixed_gate", 1000, 0.3), row("fixed_gate", 100_000, 0.7)]
    rows += [row("csa_gate", 10_000, 0.55, "checkpoint=a"), row("csa_gate", 10_000, 0.48, "checkpoint=b")]
    boot = PairedBootstrap(n_draws=50)
    shift = np.random.default_rng(0).normal(0, 0.05, size=50)

    def samples(r):
        n = boot.n_draws
        return {"ap@0.7": float(r["ap@0.7"]) + shift, "bytes_per_frame": np.full(n, float(r["bytes_per_frame"]))}

    lines = front_table(rows, "ap@0.7", samples, boot)
    a = next(line for line in lines if "checkpoint=a" in line)
    b = next(line for line in lines if "checkpoint=b" in line)
    assert "+0.050 [+0.050, +0.050]" in a and a.endswith("| holds |")
    assert "-0.020 [-0.020, -0.020]" in b and b.endswith("| fails |")  # 0.02 below the rule: past the tolerance
    assert any(line.startswith("Intervals: 95 % paired bootstrap") for line in lines)


def test_the_privileged_oracle_and_the_gates_are_read_against_the_best_deployable_rule_point():
    sys.path.insert(0, str(ROOT / "scripts"))
    from pareto import best_rule_table, front_table

    from hydracollab_env.bootstrap import PairedBootstrap

    def row(policy, b, ap, param="-"):
        return {"policy": policy, "param": param, "bytes_per_frame": str(b), "ap@0.7": str(ap)}

    rows = [row("where2comm", 1000, 0.4), row("fixed_gate", 100_000, 0.7, "type=lidar"), row("late_only", 50, 0.5)]
    rows += [row("oracle", 10**6, 0.9, "iou=0.9"), row("type_oracle", 9000, 0.76, "gamma=1.0")]  # privileged: not rules
    rows += [row("csa_gate", 10_000, 0.65, "checkpoint=a")]
    boot = PairedBootstrap(n_draws=40)
    noise = {r["policy"]: np.random.default_rng(k).normal(0, 0.01, 40) for k, r in enumerate(rows)}

    def samples(r):
        return {
            "ap@0.7": float(r["ap@0.7"]) + noise[r["policy"]],
            "bytes_per_frame": np.full(40, float(r["bytes_per_frame"])),
        }

    lines = best_rule_table(rows, "ap@0.7", samples, boot)
    assert "fixed_gate type=lidar: AP@0.7 0.700" in lines[1]  # the best rule, whatever its bytes; never an oracle
    oracle = next(line for line in lines if line.startswith("| type_oracle"))
    gate = next(line for line in lines if line.startswith("| csa_gate"))
    assert "(privileged)" in oracle and "+0.060" in oracle and oracle.endswith("| holds |")
    assert "-0.050" in gate and gate.endswith("| fails |")
    d = noise["type_oracle"] - noise["fixed_gate"]
    assert f"[{0.06 + np.quantile(d, 0.025):+.3f}," in oracle  # the paired draws' difference, not two intervals
    assert best_rule_table(rows, "ap@0.7")[-1].endswith("| - |")  # without frames: no interval, no verdict
    assert any(line.startswith("| type_oracle gamma=1.0 (privileged)") for line in front_table(rows, "ap@0.7"))


def test_pareto_keeps_each_points_frames_and_prints_intervals(tmp_path):
    from hydracollab_env.bootstrap import EpisodeFrames

    out = tmp_path / "p"
    run("scripts/pareto.py", "--quick", "--out", str(out), "--policies", "no_comm,where2comm", *TINY,
        "--bootstrap", "20")  # fmt: skip
    rows = list(csv.DictReader((out / "results.csv").open()))
    frames = sorted((out / "frames").glob("*.npz"))
    assert len(frames) == len(rows)
    for f in frames:
        ef = EpisodeFrames.load(f)
        assert ef.n_episodes == 1 and len(ef.frame_episode) > 0
    text = (out / "tables.md").read_text()
    assert "AP@0.7 95 % CI" in text and "20 resamples" in text
    # one episode: no interval and no firm verdict anywhere (hardening IV, 7: it printed [0.177, 0.177])
    assert not re.search(r"\[[-+]?\d", text) and "| holds |" not in text and "| fails |" not in text
    bad = subprocess.run(
        [sys.executable, "scripts/pareto.py", "--bootstrap", "0", "--out", str(tmp_path / "x")],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert bad.returncode == 2 and "--bootstrap" in bad.stderr
    huge = subprocess.run(
        [sys.executable, "scripts/pareto.py", "--bootstrap", "200000000", "--out", str(tmp_path / "y")],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert huge.returncode == 2 and "[1, 100000]" in huge.stderr and not (tmp_path / "y").exists()  # hardening IV, 20


@pytest.mark.claims
def test_headroom_study_quick_runs_resumes_and_ships_a_deployable_student(tmp_path):
    from agents import checkpoint as ckpt

    out = tmp_path / "h"
    args = ["scripts/headroom_study.py", "--quick", "--out", str(out), "--bootstrap", "20", "--ship", str(tmp_path)]
    run(*args)
    rows = list(csv.DictReader((out / "results.csv").open()))
    names = [r["name"] for r in rows]
    assert {"fixed lidar", "fixed radar", "fixed lidar+radar", "type_oracle", "imitation full",
            "imitation privileged"} <= set(names)  # fmt: skip
    assert {r["name"] for r in rows if r["privileged"] == "True"} == {"type_oracle", "imitation privileged"}
    oracle = next(r for r in rows if r["name"] == "type_oracle")
    assert abs(float(oracle["recovered"]) - 1.0) < 1e-9 and float(oracle["margin"]) >= 0  # it is the headroom
    for r in rows:
        assert 0 <= float(r["headline"]) <= 1 and float(r["ci_lo"]) <= float(r["headline"]) + 1e-9
    assert (out / "headroom.png").stat().st_size > 10_000 and "Headroom study" in (out / "study.md").read_text()
    study = (out / "study.md").read_text()
    versus = study.split("Every RL gate against every fixed gate")[1].split("\n\n")[1].splitlines()[2:]
    assert versus and all(sum(line.count(v) for v in (" holds", " fails", " tie")) == 3 for line in versus)
    first = (out / "results.csv").read_text()
    run(*args)  # resumes: the students and every row are reused
    assert (out / "results.csv").read_text() == first
    model, meta = ckpt.load(tmp_path / "imitation.pt")
    assert meta["credit"] == "imitation" and meta["teacher"] == "type_oracle" and model.cfg.sensor_info == 0
    # hardening IV, 17: what a resume reads back is checked; a bad file stops the run naming it
    import io
    import pickle
    import zipfile

    student = sorted((out / "students").glob("*.pt"))[0]
    good = student.read_bytes()
    zipped = io.BytesIO()
    with zipfile.ZipFile(zipped, "w") as z:
        z.writestr("data.txt", "not torch")
    for bad in (good[: len(good) // 2], os.urandom(4096), zipped.getvalue(), pickle.dumps({"state_dict": 1})):
        student.write_bytes(bad)
        res = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert res.returncode != 0 and "Traceback" not in res.stderr and student.name in res.stderr, res.stderr[-800:]
    student.write_bytes(good)
    from hydracollab_env.bootstrap import EpisodeFrames

    frames = sorted((out / "frames").glob("*.npz"))[0]
    ef = EpisodeFrames.load(frames)
    if len(ef.scores):
        np.savez(frames, **{**{k: getattr(ef, k) for k in ("tp", "pred_episode", "frame_episode", "frame_gt",
                 "frame_bytes")}, "scores": np.full_like(ef.scores, np.nan), "strata": np.array(ef.strata),
                 "metric": np.array(ef.metric)})  # fmt: skip
        res = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert res.returncode != 0 and "Traceback" not in res.stderr and "not the pooled frames" in res.stderr


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["scripts/train.py", "--total-frames", "-5"], "--total-frames"),
        (["scripts/train.py", "--num-envs", "0"], "--num-envs"),
        (["scripts/train.py", "--eval-every", "0"], "--eval-every"),
        (["scripts/train.py", "--gamma", "nan"], "--gamma"),
        (["scripts/train.py", "--gamma", "1", "1"], "--gamma"),
        (["scripts/pareto.py", "--episodes", "-1"], "--episodes"),
        (["scripts/evaluate.py", "--episodes", "0"], "--episodes"),
        (["scripts/fuzz.py", "--steps", "-5"], "--steps"),
        (["scripts/link_table.py", "--episodes", "0"], "--episodes"),
        (["scripts/train.py", "--lr", "-1"], "--lr"),
        (["scripts/train.py", "--channel", "shared", "--rate-mbps", "0"], "channel.rate_mbps"),
        (["scripts/train.py", "--threshold", "2"], "reward.option_threshold"),
        (["scripts/train.py", "--set", "channel.loss=0.1"], "channel.loss"),
        (["scripts/pareto.py", "--loss", "2"], "channel.loss"),
        (["scripts/pareto.py", "--loss", "nan"], "channel.loss"),
        (["scripts/pareto.py", "--latency-frames", "500"], "channel.latency_frames"),
        (["scripts/pareto.py", "--channel", "shared", "--rate-mbps", "0"], "channel.rate_mbps"),
        (["scripts/pareto.py", "--rate-mbps", "3"], "--rate-mbps"),
        (["scripts/fuzz.py", "--steps", "10", "--set", "channel.loss=0.1"], "channel.loss"),
        (["scripts/bench.py", "--seconds", "0.1", "--set", "reward.peer_credit=true"], "channel.mode"),
        # hardening IV, 15: a bad --param was a raw traceback once the bank had loaded
        (["scripts/evaluate.py", "--policy", "where2comm", "--param", "threshold=abc"], "--param"),
        (["scripts/evaluate.py", "--policy", "where2comm", "--param", "nokey=1"], "--param"),
        (["scripts/evaluate.py", "--policy", "where2comm", "--param", "threshold=2"], "--param"),
        (["scripts/evaluate.py", "--policy", "where2comm", "--param", "threshold=NaN"], "--param"),
        (["scripts/evaluate.py", "--policy", "csa_gate", "--param", "checkpoint=nope.pt"], "--param"),
        (["scripts/replay.py", "--policy", "where2comm", "--param", "threshold=2"], "--param"),
        (
            ["scripts/replay.py", "--policy", "no_comm", "--compare", "fixed_gate", "--compare-param", "type=x"],
            "--compare-param",
        ),
    ],
)
def test_regression_a_bad_count_is_a_usage_error_naming_the_flag_before_any_work(args, flag, tmp_path):
    """Issue 35 items 2, 10, 13 and 14: counts below their range, non-finite or repeated gammas, a flag's
    value out of its config range and a --set that the script's own settings make invalid stop at the
    command line (exit 2), naming the flag or key, instead of running a NaN row, an untrained gate or
    crashing minutes later."""
    has_out = any(s in args[0] for s in ("train", "pareto", "link_table"))
    code, err = main_in_process(*args, *(["--out", str(tmp_path / "o")] if has_out else []))
    assert code == 2 and flag in err, err[-800:]
    assert not (tmp_path / "o").exists()


def test_regression_two_gammas_that_print_alike_get_two_run_folders():
    sys.path.insert(0, str(ROOT / "scripts"))
    from cli import run_name

    assert run_name("gamma", 1.0) == "gamma_1" and run_name("gamma", 0.25) == "gamma_0.25"  # the shipped names
    a, b = run_name("gamma", 0.1234567), run_name("gamma", 0.1234568)
    assert a != b and float(a.split("_", 1)[1]) == 0.1234567 and float(b.split("_", 1)[1]) == 0.1234568


def test_regression_link_table_refuses_another_runs_folder_and_a_set_of_what_it_sweeps(tmp_path):
    """Issue 35 items 1 and 4: a rerun with other arguments kept the old run's rows (run.json was written,
    never read); a --set of a swept key was silently overridden by the grid. Both stop before any work."""
    out = tmp_path / "lt"
    out.mkdir()
    (out / "run.json").write_text(json.dumps({"scenario": "v2xr", "episodes": 1, "set": [], "policies": []}))
    cmd = [sys.executable, "scripts/link_table.py", "--episodes", "2", "--out", str(out), "--set", "scene.weather=fog"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "holds results of another run" in res.stderr
    assert not (out / "results.csv").exists()
    cmd = [sys.executable, "scripts/link_table.py", "--out", str(tmp_path / "o"), "--set", "channel.pose_noise_m=0.3"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "channel.pose_noise_m" in res.stderr and not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("args", "key"),
    [
        (["scripts/pareto.py", "--channel", "shared", "--rate-mbps", "6", "--set", "channel.rate_mbps=3"],
         "channel.rate_mbps"),
        (["scripts/pareto.py", "--set", "channel.mode=shared"], "channel.mode"),
        (["scripts/pareto.py", "--set", "scene.split=train"], "scene.split"),
        (["scripts/evaluate.py", "--policy", "no_comm", "--set", "scene.split=train"], "scene.split"),
        # hardening IV, 6: it ran one 5-agent env four times and printed it as the 5 / 8 / 16 / 32 table
        (["scripts/bench.py", "--agent-sweep", "--set", "agents.n_cav=3", "--set", "comm.max_peers=2"],
         "agents.n_cav"),
    ],
)  # fmt: skip
def test_regression_a_set_of_what_a_flag_owns_is_refused_naming_the_flag(args, key, tmp_path):
    """Issue 35 item 5: --set channel.rate_mbps=3 ran at 3 Mbps into rate_6/, --set scene.split=train reported
    "test": the flag names the folder and the labels, so the same key in --set is a usage error."""
    res = subprocess.run([sys.executable, *args] + (["--out", str(tmp_path / "o")] if "pareto" in args[0] else []),
                         cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 2 and key in res.stderr and "use that flag" in res.stderr


@pytest.mark.claims
def test_regression_a_gate_trains_and_resumes_under_latency(tmp_path):
    """Issue 35 item 12: with channel.latency_frames > 0 train.py died after its first iteration, saving
    state.pt (VectorEnv.snapshot refuses: messages in flight cannot be carried). It saves the rest now,
    and a resume starts the scenes anew from (seed, iteration), saying so; no row is lost or doubled."""
    tiny = ["--bank-episodes", "2", "--max-cycles", "6", "--eval-every", "1", "--eval-episodes", "1",
            "--final-episodes", "1", "--threads", "1", "--out", str(tmp_path),
            "--set", "channel.latency_frames=1"]  # fmt: skip
    run("scripts/train.py", "--total-frames", "200", *tiny)
    res = run("scripts/train.py", "--total-frames", "400", "--resume", *tiny)
    assert "resuming under latency" in res.stdout + res.stderr
    rows = list(csv.DictReader((tmp_path / "gamma_1" / "metrics.csv").open()))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    assert (tmp_path / "gamma_1" / "gate.pt").exists()


@pytest.mark.parametrize(
    ("script", "own"),
    [("scripts/pareto.py", "run.json"), ("scripts/pareto.py", "results.csv"), ("scripts/link_table.py", "results.csv")],
)
@pytest.mark.parametrize("kind", ["fifo", "link to /dev/zero"])
def test_regression_a_fifo_or_device_in_place_of_a_scripts_own_file_stops_it_naming_the_file(
    script, own, kind, tmp_path
):
    """Issue 35 item 11: a FIFO (or a link to /dev/zero) as pareto's run.json / results.csv or link_table's
    results.csv blocked the script or filled the memory; each is refused, naming the file, in seconds."""
    out = tmp_path / "o"
    out.mkdir()
    target = out / own
    if kind == "fifo":
        os.mkfifo(target)
    else:
        target.symlink_to("/dev/zero")
    args = ["--quick"] if "pareto" in script else ["--episodes", "1"]
    res = subprocess.run([sys.executable, script, *args, "--out", str(out)], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert res.returncode != 0 and "not a regular file" in res.stderr and own in res.stderr, res.stderr[-800:]


def test_regression_train_resume_refuses_a_fifo_as_its_metrics(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    from cli import read_own, read_rows

    fifo = tmp_path / "metrics.csv"
    os.mkfifo(fifo)
    with pytest.raises(SystemExit, match="not a regular file"):
        read_own(fifo, binary=True)  # a headroom student's .pt is read through the same gate
    with pytest.raises(SystemExit, match="not a regular file"):
        read_rows(fifo)
    assert read_own(tmp_path / "missing.csv") is None
    big = tmp_path / "big.csv"
    big.write_text("iteration\n1\n")
    assert read_rows(big) == [{"iteration": "1"}]


def test_replay_draws_a_frame_of_every_registered_policy():
    sys.path.insert(0, str(ROOT / "scripts"))
    import replay

    import baselines
    import hydracollab_env as hc

    env = hc.parallel_env("v2xr", scene={"split": "test", "bank_episodes": {"train": 2, "test": 2}})
    for name in baselines.available():
        steps = replay.record(env, baselines.make_for(env, name), episode=1, ego=1, frames=2)
        assert len(steps) == 2 and [s["frame"].index for s in steps] == [0, 1], name
        assert all(s["request"].shape == (env.n_peers, env.n_types) for s in steps), name
        (image,) = replay.render(env, {name: steps[:1]}, ego=1, dpi=40)
        assert image.shape == (int(replay.PANEL_IN[1] * 40), int(replay.PANEL_IN[0] * 40), 3), name
        assert image.std() > 10, name  # something is drawn


def test_replay_writes_a_gif_of_two_policies_side_by_side(tmp_path):
    from PIL import Image

    out = tmp_path / "ep.gif"
    bank = ["--set", 'scene.bank_episodes={"train": 2, "test": 2}']
    args = ["--policy", "hydracollab_rule", "--compare", "where2comm", "--frames", "3", "--dpi", "50"]
    done = run("scripts/replay.py", *args, *bank, "--out", str(out))
    assert "wrote" in done.stdout and "where2comm" in done.stdout
    with Image.open(out) as gif:
        assert gif.n_frames == 3 and gif.size == (2 * 6.4 * 50, 4.8 * 50)
    bad = subprocess.run(
        [sys.executable, "scripts/replay.py", "--policy", "where2com", "--out", str(tmp_path / "x.gif")],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert bad.returncode == 2 and "where2comm" in bad.stderr and not (tmp_path / "x.gif").exists()


@pytest.mark.claims
@pytest.mark.slow
def test_a_fresh_pareto_quick_reproduces_the_committed_quick_results_byte_for_byte(tmp_path):
    """docs/results/pareto_v2xr_quick is what `pareto.py --quick` writes on a fresh clone (the plot's
    bytes depend on the matplotlib build, so only the tables and rows are compared)."""
    out = tmp_path / "quick"
    run("scripts/pareto.py", "--quick", "--out", str(out), timeout=1800)
    committed = ROOT / "docs" / "results" / "pareto_v2xr_quick"
    for name in ("tables.md", "results.csv", "run.json"):
        assert (out / name).read_bytes() == (committed / name).read_bytes(), f"{name}: regenerate it"


@pytest.mark.claims
def test_transfer_study_quick_runs_resumes_and_marks_every_oracle_row(tmp_path):
    out = tmp_path / "t"
    run("scripts/transfer_study.py", "--quick", "--out", str(out), "--bootstrap", "200")
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [(r["setting"], r["policy"]) for r in rows][:7] == [
        ("v1", p)
        for p in ("fixed lidar", "fixed radar", "fixed lidar+radar", "oracle B", "oracle A->B", "stale oracle",
                  "context oracle")
    ]  # fmt: skip
    assert {r["setting"] for r in rows} == {"v1", "all"}
    for r in rows:
        assert 0.0 <= float(r["headline"]) <= 1.0 and float(r["ci_lo"]) <= float(r["ci_hi"])
    best = max(float(r["headline"]) for r in rows if r["setting"] == "v1" and r["policy"].startswith("fixed"))
    for r in (r for r in rows if r["setting"] == "v1"):
        assert float(r["margin"]) == pytest.approx(float(r["headline"]) - best, abs=1e-12)
    assert (out / "transfer.png").stat().st_size > 0 and "PRIVILEGED" in (out / "transfer.md").read_text()
    before = (out / "results.csv").read_bytes()
    again = run("scripts/transfer_study.py", "--quick", "--out", str(out), "--bootstrap", "200")
    assert (out / "results.csv").read_bytes() == before  # resumed: nothing rerun, nothing duplicated
    assert "oracle A" not in again.stderr


@pytest.mark.claims
def test_credit_study_quick_gives_every_policy_its_three_scores_and_both_agreements(tmp_path):
    out = tmp_path / "c"
    run("scripts/credit_study.py", "--quick", "--out", str(out), "--bootstrap", "200")
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 14 and len({r["policy"] for r in rows}) == 14
    for r in rows:
        for k in ("dataset_ap", "frame_ap"):
            assert 0.0 <= float(r[k]) <= 1.0 and float(r[k + "_lo"]) <= float(r[k]) + 1e-9
    agreement = {r["score"]: r for r in csv.DictReader((out / "agreement.csv").open())}
    assert set(agreement) == {"per-frame AP", "dataset value"}
    for a in agreement.values():
        assert -1.0 <= float(a["spearman_lo"]) <= float(a["spearman_hi"]) <= 1.0
    text = (out / "credit.md").read_text()
    assert "Pairs the per-frame AP orders the other way round" in text and (out / "credit.png").stat().st_size > 0


@pytest.mark.claims
def test_joint_ceiling_quick_rows_margins_and_a_resume_that_reruns_nothing(tmp_path):
    from baselines.joint_oracle import CANDIDATES

    out = tmp_path / "j"
    args = ("--quick", "--rate-mbps", "3", "--bootstrap", "200", "--out", str(out))
    run("scripts/joint_ceiling.py", *args)
    rows = list(csv.DictReader((out / "rate_3" / "results.csv").open()))
    assert len(rows) == len(CANDIDATES) + 2 and [r["policy"] for r in rows[-2:]] == ["joint B", "joint A->B"]
    rules = rows[: len(CANDIDATES)]
    best = max(float(r["headline"]) for r in rules)
    for r in rows:
        assert 0.0 <= float(r["headline"]) <= 1.0 and float(r["ci_lo"]) <= float(r["ci_hi"])
        assert float(r["margin"]) == pytest.approx(float(r["headline"]) - best, abs=1e-12)
        assert float(r["air_bytes_per_frame"]) <= 3e6 * 0.1 / 8 + 1e-6  # within the channel's capacity
    shares = [float(r["share"]) for r in csv.DictReader((out / "rate_3" / "choices.csv").open())]
    assert len(shares) == len(CANDIDATES) and sum(shares) == pytest.approx(1.0)
    assert "(privileged)" in (out / "ceiling.md").read_text()
    before = (out / "rate_3" / "results.csv").read_bytes()
    again = run("scripts/joint_ceiling.py", *args)
    assert (out / "rate_3" / "results.csv").read_bytes() == before and "joint A" not in again.stderr


def test_a_run_folder_in_use_or_holding_another_run_is_refused_and_force_starts_it_over(tmp_path):
    """Hardening IV, 2 and 3: two runs into one --out both exited 0 with one's results lost; train.py
    without --resume overwrote a finished run, also with another config."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from run_folder import LOCK

    out = tmp_path / "p"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; sys.path.insert(0, 'scripts'); from run_folder import claim; "
         "claim(sys.argv[1], 'pareto.py'); print('held', flush=True); time.sleep(120)", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        second = subprocess.run(
            [sys.executable, "scripts/pareto.py", "--quick", "--policies", "no_comm", "--out", str(out), *TINY],
            cwd=ROOT, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert second.returncode != 0 and f"in use by pareto.py (pid {holder.pid}" in second.stderr
        assert not (out / "results.csv").exists()
    finally:
        holder.kill()
        holder.wait()
    run("scripts/pareto.py", "--quick", "--policies", "no_comm", "--out", str(out), *TINY)  # the dead holder's lock
    assert len(list(csv.DictReader((out / "results.csv").open()))) == 1 and not (out / LOCK).exists()

    train = tmp_path / "t"
    cmd = ["scripts/train.py", "--total-frames", "10", "--frames-per-batch", "10", "--num-envs", "2",
           "--max-cycles", "5", "--bank-episodes", "2", "--eval-episodes", "1", "--final-episodes", "1",
           "--out", str(train)]  # fmt: skip
    run(*cmd)
    first = (train / "gamma_1" / "gate.pt").read_bytes()
    again = subprocess.run([sys.executable, *cmd, "--lr", "0.01"], cwd=ROOT, capture_output=True, text=True)
    assert again.returncode != 0 and "holds a run" in again.stderr and "--force" in again.stderr
    assert (train / "gamma_1" / "gate.pt").read_bytes() == first  # untouched
    run(*cmd, "--lr", "0.01", "--force")
    assert (train / "gamma_1" / "gate.pt").read_bytes() != first
    both = subprocess.run([sys.executable, *cmd, "--resume", "--force"], cwd=ROOT, capture_output=True, text=True)
    assert both.returncode == 2 and "one of them" in both.stderr


def test_the_rate_summary_covers_every_rate_the_folder_holds_and_any_policy_mix(tmp_path):
    """Hardening IV, 4: a second run's rates.csv held only its own rates; a policy missing at one rate
    ended in a raw StopIteration after all the work."""
    out = tmp_path / "r"
    sweep = ["scripts/pareto.py", "--channel", "shared", "--quick", "--out", str(out), *TINY]
    run(*sweep, "--rate-mbps", "3", "--policies", "no_comm,late_only")
    run(*sweep, "--rate-mbps", "3", "6", "--policies", "no_comm")
    run(*sweep, "--rate-mbps", "12", "--policies", "no_comm")
    rows = list(csv.DictReader((out / "rates.csv").open()))
    assert sorted({float(r["rate_mbps"]) for r in rows}) == [3.0, 6.0, 12.0]
    assert sorted((r["rate_mbps"], r["policy"]) for r in rows) == [
        ("12", "no_comm"), ("3", "late_only"), ("3", "no_comm"), ("6", "no_comm")
    ]  # fmt: skip
    assert (out / "ap_vs_rate.png").stat().st_size > 10_000
    other = run(*sweep[:-len(TINY)], "--max-cycles", "3", "--bank-episodes", "2", "--episodes", "1",
                "--rate-mbps", "24", "--policies", "no_comm")  # fmt: skip
    assert "holds another sweep's results" in other.stderr
    assert {r["rate_mbps"] for r in csv.DictReader((out / "rates.csv").open())} == {"24"}


def test_a_gate_that_does_not_fit_the_neighbourhood_is_left_out_of_a_sweep_not_a_traceback(tmp_path):
    """Hardening IV, 14: with comm.max_peers != A - 1 both scripts died at csa_gate (a raw CheckpointError
    "made for n_peers = 4, this env has 3") after building the bank, with no row written."""
    out = tmp_path / "p"
    done = run("scripts/pareto.py", "--quick", "--policies", "no_comm,csa_gate", "--out", str(out), *TINY,
               "--set", "comm.max_peers=3")  # fmt: skip
    assert "left out of the sweep" in done.stderr and "n_peers = 4, this env has 3" in done.stderr
    assert [r["policy"] for r in csv.DictReader((out / "results.csv").open())] == ["no_comm"]
    link = run("scripts/link_table.py", "--episodes", "1", "--policies", "no_comm,csa_gate", "--out",
               str(tmp_path / "l"), "--set", "comm.max_peers=3", "--set", "episode.max_cycles=3",
               "--set", 'scene.bank_episodes={"train": 2, "test": 2}')  # fmt: skip
    assert "csa_gate left out" in link.stderr
    assert {r["policy"] for r in csv.DictReader((tmp_path / "l" / "results.csv").open())} == {"no_comm"}


def test_replay_checks_its_target_before_any_rendering(tmp_path):
    """Hardening IV, 18: --out into a folder or under a regular file failed only after all the rendering."""
    (tmp_path / "d.gif").mkdir()
    (tmp_path / "f").write_text("x")
    for out, why in ((tmp_path / "d.gif", "is a folder"), (tmp_path / "f" / "a" / "e.gif", "is a file, not a folder")):
        res = subprocess.run([sys.executable, "scripts/replay.py", "--policy", "no_comm", "--out", str(out)],
                             cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
        assert res.returncode == 2 and why in res.stderr and "Traceback" not in res.stderr


def test_replay_labels_each_slot_by_who_sits_in_it_and_draws_any_neighbourhood(tmp_path):
    """Hardening IV, 5: with comm.max_peers every label and colour followed possible_agents order while slot p
    held the p-th nearest agent; v2xr_dense with max_peers 2 or 8 crashed (IndexError, shape mismatch)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from replay import record, slot_occupants

    import baselines
    import hydracollab_env as hc

    env = hc.parallel_env("v2xr", scene={"split": "test", "bank_episodes": {"train": 2, "test": 2}},
                          episode={"max_cycles": 2}, comm={"max_peers": 4})  # fmt: skip
    ego = env.possible_agents.index("cav_2")
    steps = record(env, baselines.make_for(env, "where2comm"), 0, ego, 1)
    env.reset(seed=0, options={"episode": 0})
    pose = env.frame_state.frame.agent_pose[:, :2]
    d = np.hypot(*(pose - pose[ego]).T)
    d[ego] = np.inf
    nearest = [env.possible_agents[j] for j in np.argsort(d, kind="stable")[:4]]
    ids, labels = slot_occupants(steps[0], env.possible_agents, ego)
    assert [lab.split(" ")[0] for lab in labels] == nearest  # the nearest first, as the slots hold them
    for mp in ("2", "8"):
        run("scripts/replay.py", "--policy", "where2comm", "--scenario", "v2xr_dense", "--frames", "1",
            "--set", f"comm.max_peers={mp}", "--out", str(tmp_path / f"r{mp}.gif"))  # fmt: skip
        assert (tmp_path / f"r{mp}.gif").stat().st_size > 1000
