"""`orl learn`: one online agent from the command line."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from helpers import ok, run

from orl_cli.errors import Terminated
from orl_cli.online import agent as online
from orl_cli.store.taskfiles import ONLINE_SCHEMA


def test_learn_json_with_the_true_model():
    res = ok("learn", "--method", "true", "--strategy", "greedy", "--steps", 200, "--json")
    s = json.loads(res.stdout)
    assert s["final_value"] == pytest.approx(s["optimal_value"], abs=1e-12)
    assert s["steps_to_1pct"] == s["steps_to_5pct"] == 0 and s["regret"] == 0.0
    # the optimal greedy policy has no value gap; its realised returns still fall short of
    # V* or exceed it, episode by episode
    assert s["value_gap"] == 0.0 and s["return_shortfall"] != 0.0
    assert [c["step"] for c in s["checkpoints"]] == [0, 100, 200]
    assert s["checkpoints"][0]["effective_count"] is None  # NaN is not JSON


def test_learn_summary_and_out_file(tmp_path):
    out = tmp_path / "cp.parquet"
    res = ok(
        "learn", "--method", "Comp(1)", "--strategy", "optimistic", "--steps", 400,
        "--refit-every", 50, "--checkpoint-every", 50, "--seed", 3, "--out", out, "-q",
    )  # fmt: skip
    assert "Comp(1), optimistic: 400 steps" in res.stdout
    assert "greedy value gap" in res.stdout and "within 5 %" in res.stdout
    assert "agent's return shortfall" in res.stdout
    assert "wrote 9 checkpoints" in res.stderr
    df = pd.read_parquet(out)
    assert list(df.columns) == ONLINE_SCHEMA.names and df["step"].tolist() == list(
        range(0, 401, 50)
    )
    again = json.loads(
        ok("learn", "--method", "Comp(1)", "--steps", 400, "--refit-every", 50,
           "--checkpoint-every", 50, "--seed", 3, "--json").stdout
    )  # fmt: skip
    assert [c["value"] for c in again["checkpoints"]] == df["value"].tolist()


@pytest.mark.parametrize(
    "args, message",
    [
        (("--strategy", "ucb"), "error: unknown strategy 'ucb'"),
        (("--steps", 0), "error: steps = 0"),
        (("--method", "Comp(q)"), "error: unknown method"),
        (("--epsilon", 2), "error: epsilon start = 2.0"),
        (("--world", "nowhere.txt"), "error: cannot read layout file nowhere.txt"),
    ],
)
def test_learn_bad_input_is_one_line(args, message, tmp_path):
    res = run("learn", *args, "--steps" if "--steps" not in args else "--seed", 10)
    assert res.exit_code == 2
    assert res.stderr.startswith(message) and len(res.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("signal_, status", [(KeyboardInterrupt, 130), (Terminated, 143)])
def test_ctrl_c_keeps_the_checkpoints(tmp_path, monkeypatch, signal_, status):
    """Ctrl-C exits 130, SIGTERM (raised as Terminated) 143; both keep what was recorded."""
    real = online.run_agent

    def interrupted(*args, on_checkpoint=None, **kwargs):
        def stop(cp):
            on_checkpoint(cp)
            if cp.step == 200:
                raise signal_

        return real(*args, on_checkpoint=stop, **kwargs)

    monkeypatch.setattr(online, "run_agent", interrupted)
    out = tmp_path / "cp.parquet"
    res = run("learn", "--method", "Comp(1)", "--steps", 1000, "--out", out, "-q")
    assert res.exit_code == status and "interrupted after 200 steps" in res.stderr
    assert pd.read_parquet(out)["step"].tolist() == [0, 100, 200]
