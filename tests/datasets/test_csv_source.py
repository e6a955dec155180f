"""Data from a CSV log (``orl data --from-csv``): the MDP's spaces come from the data and the
truth, with no world file; a hand-derived 6-state chain checks the values."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import ok, run

from orl_cli.datasets.csvsource import csv_dataset
from orl_cli.datasets.dataset import load_dataset
from orl_cli.errors import OrlError
from orl_cli.planning.metrics import optimal_value

CHAIN = ["s0", "s1", "s2", "s3", "s4"]  # and the goal "g": six states
P_GO, GAMMA = 0.7, 0.9


def chain_value() -> float:
    """V(s4) = p (1 + 0) + (1 - p) g V(s4); V(s_i) = p g V(s_i+1) + (1 - p) g V(s_i)."""
    v = P_GO / (1 - (1 - P_GO) * GAMMA)
    for _ in range(4):
        v = P_GO * GAMMA * v / (1 - (1 - P_GO) * GAMMA)
    return v


def write(tmp_path, n=400, seed=0, outcome=False):
    rng = np.random.default_rng(seed)
    nxt = dict(zip(CHAIN, CHAIN[1:] + ["g"], strict=True))
    rows = ["state,action,next_state,reward,done" + (",outcome" if outcome else "")]
    for _ in range(n):
        s, a = CHAIN[rng.integers(5)], ["go", "wait"][rng.integers(2)]
        moved = a == "go" and rng.random() < P_GO
        s2 = nxt[s] if moved else s
        extra = ("," + ("forward" if moved else "stay")) if outcome else ""
        rows.append(f"{s},{a},{s2},{int(s2 == 'g')},{int(s2 == 'g')}{extra}")
    (tmp_path / "log.csv").write_text("\n".join(rows) + "\n")
    truth = ["state,action,next_state,prob,reward,done"]
    for s in CHAIN:
        g = int(nxt[s] == "g")
        truth += [
            f"{s},go,{nxt[s]},{P_GO},{g},{g}",
            f"{s},go,{s},{1 - P_GO},0,0",
            f"{s},wait,{s},1,0,0",
        ]
    (tmp_path / "truth.csv").write_text("\n".join(truth) + "\n")
    return tmp_path / "log.csv", tmp_path / "truth.csv"


def test_a_hand_derived_chain_from_csv(tmp_path):
    log, truth = write(tmp_path)
    ds = csv_dataset(log, truth, gamma=GAMMA)
    w = ds.world
    assert (w.n_states, w.n_actions, w.n_learnable) == (6, 2, 5)
    assert w.action_names == ("go", "wait") and w.meta["state_ids"][:2] == ["g", "s0"]
    assert w.start == 1 or w.meta["state_ids"][w.start] in CHAIN
    start = csv_dataset(log, truth, gamma=GAMMA, start="s0").world
    assert optimal_value(start) == pytest.approx(chain_value(), rel=1e-12)
    d = tmp_path / "d"
    ok("data", "--from-csv", log, "--truth", truth, "--gamma", GAMMA, "--start", "s0", "--out", d)
    ev = json.loads(ok("eval", d, "--model", "true", "--json").stdout)
    assert (
        ev["optimal_value"] == pytest.approx(chain_value()) and ev["value"] == ev["optimal_value"]
    )
    rows = json.loads(ok("compare", d, "-m", "Single task", "--json").stdout)["methods"]
    assert rows[0]["kl"] < 0.1 and rows[0]["value"] == pytest.approx(chain_value())


def test_without_a_truth_what_can_be_known(tmp_path):
    log, _ = write(tmp_path, n=60)
    d = tmp_path / "d"
    ok("data", "--from-csv", log, "--out", d)
    assert load_dataset(d).world.meta["truth"].startswith("no truth known")
    rows = json.loads(ok("compare", d, "-m", "Comp(1)", "--json").stdout)
    assert rows["truth"] == "none" and "kl" not in rows["methods"][0]
    assert np.isfinite(rows["methods"][0]["cv_loglik"])


def test_outcome_classes_and_observations_from_csv(tmp_path):
    log, _ = write(tmp_path, outcome=True)
    obs = tmp_path / "obs.csv"
    obs.write_text("state,f0,f1\n" + "".join(f"{s},{i},{2 * i}\n" for i, s in enumerate(CHAIN)))
    ds = csv_dataset(log, observations=obs)
    assert ds.world.outcome_names == ("forward", "stay") and ds.world.n_outcomes == 2
    np.testing.assert_array_equal(ds.observations[:, 1], 2 * ds.observations[:, 0])
    from orl_cli.estimators import fit_dataset

    probs, _ = fit_dataset(ds, "Comp(1)", seed=0)  # pooling: one law of "forward" for all
    forward = ds.world.outcome_names.index("forward")
    go = ds.world.action_names.index("go")
    assert probs[:, go, forward] == pytest.approx(P_GO, abs=0.08)


def test_bad_csv_input_is_one_line(tmp_path):
    log, truth = write(tmp_path, n=40)
    (tmp_path / "nocol.csv").write_text("state,action\na,b\n")
    bad_truth = tmp_path / "bad_truth.csv"
    bad_truth.write_text(truth.read_text().replace(f",{P_GO},", ",0.5,", 1))
    cases = [
        (("--from-csv", tmp_path / "nocol.csv"), "missing column(s) next_state"),
        (("--from-csv", tmp_path / "none.csv"), "file not found"),
        (("--from-csv", log, "--truth", bad_truth), "sum to"),
        (("--truth", truth), "go with --from-csv"),
        (("--from-csv", log, "--start", "zz"), "--start zz"),
    ]
    for args, says in cases:
        res = run("data", *args, "--out", tmp_path / "out")
        assert res.exit_code == 2 and says in res.stderr and "Traceback" not in res.output, args
        assert not (tmp_path / "out").exists()
    with pytest.raises(OrlError, match="must hold numbers"):
        (tmp_path / "r.csv").write_text("state,action,next_state,reward\na,x,b,high\n")
        csv_dataset(tmp_path / "r.csv")
