"""The spec page (docs/spec.md) is what the code gives, and it documents exactly the code's keys."""

import re
import sys
from pathlib import Path

import numpy as np
import pytest

import hydracollab_env as hc
from hydracollab_env.decision import layout
from hydracollab_env.decision.actions import random_actions
from hydracollab_env.decision.options import n_options
from hydracollab_env.reward import scoring
from hydracollab_env.scenarios import PRESETS

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import spec_page  # noqa: E402


def documented(section: str) -> set:
    """The keys in the first column of the page's table under `## section`."""
    text = (ROOT / "docs" / "spec.md").read_text()
    body = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"^\| `([a-z_0-9]+)` \|", body, flags=re.M))


def test_the_committed_spec_page_is_what_the_code_gives():
    assert (ROOT / "docs" / "spec.md").read_text() == spec_page.page(), "run python scripts/spec_page.py"


@pytest.mark.parametrize("scenario", PRESETS)
def test_the_documented_keys_are_the_codes_keys(scenario):
    assert spec_page.observation_keys(scenario) == set(layout.OBSERVATION_DOCS) == documented("Observation")
    assert spec_page.info_keys(scenario) == set(scoring.INFO_DOCS) == set(scoring.INFO_WHEN) == documented("Info")


@pytest.mark.parametrize("option_set", ["types", "modes"])
def test_a_live_env_has_the_documented_info_keys_and_shapes(option_set):
    env = hc.parallel_env(
        "v2xr",
        scene={"split": "test", "bank_episodes": {"train": 2, "test": 2}},
        channel={"mode": "shared"},
        reward={"option_credit": True, "option_set": option_set},
    )
    obs, _ = env.reset(seed=0)
    _, _, _, _, infos = env.step(random_actions(env, np.random.default_rng(0)))
    sizes = {"P": env.n_peers, "O": n_options(option_set, env.n_types)}
    for agent, info in infos.items():
        assert set(info) == set(scoring.info_keys(env.config)), agent
        for key, value in info.items():
            shape = scoring.INFO_WHEN[key][1]
            want = tuple(sizes[s] for s in re.findall(r"[PO]", shape))
            assert np.shape(value) == want, (key, shape)
    assert set(obs[env.agents[0]]) == set(layout.observation_keys(env.config))


@pytest.mark.slow
def test_check_mode_fails_on_a_stale_page(tmp_path):
    import subprocess

    page = tmp_path / "spec.md"
    page.write_text("stale\n")
    cmd = [sys.executable, str(ROOT / "scripts" / "spec_page.py"), "--out", str(page)]
    assert subprocess.run([*cmd, "--check"], capture_output=True).returncode == 1
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    assert subprocess.run([*cmd, "--check"], capture_output=True).returncode == 0


def test_check_reads_no_more_than_the_page_and_a_bad_out_is_a_usage_error(tmp_path, capsys):
    """Hardening IV, 19: --check read the whole file (a 6 GB sparse file: MemoryError; non-UTF-8: a raw
    UnicodeDecodeError); --out a folder or '' were raw errors."""
    text = spec_page.page()
    good = tmp_path / "spec.md"
    good.write_text(text)
    assert spec_page.same_as(good, text)
    big = tmp_path / "big.md"
    with big.open("wb") as f:
        f.truncate(6 * 2**30)  # sparse: no disk, but read whole it would be 6 GB
    assert not spec_page.same_as(big, text)
    odd = tmp_path / "odd.md"
    odd.write_bytes(b"\xff\xfe" + text.encode()[2:])
    assert not spec_page.same_as(odd, text)
    for bad in ([], ["--check"]):
        for out in (str(tmp_path), "", str(tmp_path / "page.txt")):
            with pytest.raises(SystemExit) as exc:
                spec_page.main([*bad, "--out", out])
            assert exc.value.code == 2 and "expected a .md file path" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        spec_page.main(["--check", "--out", str(big)])
    assert exc.value.code == 1
