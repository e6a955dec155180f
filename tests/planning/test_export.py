"""`orl export` and orl_cli.planning.export: the dense MDP with an absorbing state, solved by
QuantEcon's DiscreteDP, gives orl's values and policies; the pymdptoolbox and npz layouts; size
refusal."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import ok, run
from quantecon.markov import DiscreteDP

from orl_cli.datasets.dataset import load_dataset, sample_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import fit_dataset
from orl_cli.planning.export import dense_mdp, dense_nbytes, read_export, write_export
from orl_cli.planning.metrics import optimal_value, policy_value
from orl_cli.planning.policy import plan_policy, read_policy
from orl_cli.planning.solve import q_values, sparse_model
from orl_cli.world.terrains import ACTIONS, N_ACTIONS


@pytest.fixture(scope="module")
def fitted(default_world):
    ds = sample_dataset(default_world, 150, seed=2)
    return fit_dataset(ds, "Comp(2)", seed=0)[0]


def solve(R, Q, beta):
    return DiscreteDP(R, Q, float(beta)).solve(method="policy_iteration")


def assert_same_policy(world, probs, orl_policy, sigma):
    """QuantEcon's actions are orl's, up to exact ties (both best within 1e-9)."""
    n = world.n_learnable
    Q = q_values(sparse_model(world, probs), orl_policy.values)
    rows = np.arange(n)
    assert (Q[rows, sigma[:n]] >= Q.max(axis=1) - 1e-9).all()
    gap = np.sort(Q, axis=1)[:, -1] - np.sort(Q, axis=1)[:, -2]
    clear = gap > 1e-9
    assert clear.sum() >= n // 4  # an open grid has many exact ties (down = right)
    np.testing.assert_array_equal(sigma[:n][clear], orl_policy.actions[clear])


def test_absorbing_state_and_rows(default_world):
    w = default_world
    mdp = dense_mdp(w, w.true_outcome_probs)
    n = w.n_learnable
    assert mdp.Q.shape == (n + 1, N_ACTIONS, n + 1) and mdp.R.shape == (n + 1, N_ACTIONS)
    np.testing.assert_allclose(mdp.Q.sum(axis=2), 1.0, atol=1e-12)
    assert mdp.absorbing == n and (mdp.Q[n, :, n] == 1).all() and (mdp.R[n] == 0).all()
    np.testing.assert_array_equal(mdp.state_ids, np.append(w.learnable_states, -1))
    assert mdp.state_ids[mdp.start] == w.start
    # mass into the absorbing state is the mass of the terminal outcomes
    term = (w.true_outcome_probs * w.outcome_terminal[:, None, :]).sum(axis=2)
    np.testing.assert_allclose(mdp.Q[:n, :, n], term, atol=1e-15)
    reward = (w.true_outcome_probs * w.outcome_rewards).sum(axis=2)
    np.testing.assert_allclose(mdp.R[:n], reward, atol=1e-15)
    assert dense_nbytes(w) == mdp.Q.nbytes


@pytest.mark.parametrize("name", ["default_world", "terrain_world"])
def test_quantecon_solves_the_true_model_to_orls_optimum(tmp_path, request, name):
    w = request.getfixturevalue(name)
    path = tmp_path / "qe.npz"
    write_export(path, w, w.true_outcome_probs, "quantecon", meta={"model": "true"})
    f = read_export(path)
    res = solve(f["R"], f["Q"], f["beta"])
    start = int(f["start"])
    assert res.v[start] == pytest.approx(optimal_value(w), abs=1e-10)
    policy = plan_policy(w, w.true_outcome_probs)
    np.testing.assert_allclose(res.v[:-1], policy.values, atol=1e-10)
    assert_same_policy(w, w.true_outcome_probs, policy, res.sigma)
    assert f["meta"]["world"] == w.fingerprint and f["meta"]["model"] == "true"


def test_quantecon_solves_a_fitted_model_to_orls_values(tmp_path, default_world, fitted):
    w = default_world
    path = tmp_path / "qe.npz"
    write_export(path, w, fitted, "quantecon")
    f = read_export(path)
    res = solve(f["R"], f["Q"], f["beta"])
    policy = plan_policy(w, fitted)
    start = int(f["start"])
    assert res.v[start] == pytest.approx(policy.start_value, abs=1e-10)
    np.testing.assert_allclose(res.v[:-1], policy.values, atol=1e-10)
    assert_same_policy(w, fitted, policy, res.sigma)
    # QuantEcon's policy, evaluated on the exported true model: orl eval's value
    true = dense_mdp(w, w.true_outcome_probs)
    v = DiscreteDP(true.R, true.Q, true.gamma).evaluate_policy(res.sigma)
    assert v[true.start] == pytest.approx(policy_value(w, fitted), abs=1e-10)
    assert abs(policy.start_value - optimal_value(w)) > 1e-3  # a fitted model, not the truth


def test_mdptoolbox_layout(tmp_path, small_world):
    w = small_world
    qe = dense_mdp(w, w.true_outcome_probs)
    path = tmp_path / "mdp.npz"
    write_export(path, w, w.true_outcome_probs, "mdptoolbox")
    f = read_export(path)
    P, R = f["P"], f["R"]
    assert P.shape == (N_ACTIONS, qe.n_states, qe.n_states) and R.shape == (qe.n_states, N_ACTIONS)
    for a in range(N_ACTIONS):
        np.testing.assert_array_equal(P[a], qe.Q[:, a, :])
    assert float(f["discount"]) == w.gamma
    # value iteration in pymdptoolbox's layout reaches orl's optimum
    V = np.zeros(qe.n_states)
    for _ in range(3000):
        V = np.max(R.T + w.gamma * (P @ V), axis=0)
    assert V[int(f["start"])] == pytest.approx(optimal_value(w), abs=1e-9)


def test_npz_layout_and_metadata(tmp_path, small_world):
    w = small_world
    path = tmp_path / "orl.npz"
    write_export(path, w, w.true_outcome_probs, "npz", meta={"model": "true", "method": "x"})
    with np.load(path, allow_pickle=False) as f:  # no pickle needed
        names = set(f.files)
        meta = json.loads(str(f["meta"]))
        actions = f["actions"].tolist()
    common = {"gamma", "state_ids", "absorbing", "start", "actions", "meta"}
    assert names == {"transitions", "rewards"} | common
    assert actions == list(ACTIONS)
    assert meta["schema_version"] == 1 and meta["format"] == "npz" and meta["method"] == "x"
    f = read_export(path)
    mdp = dense_mdp(w, w.true_outcome_probs)
    np.testing.assert_array_equal(f["transitions"], mdp.Q)
    np.testing.assert_array_equal(f["rewards"], mdp.R)
    assert int(f["absorbing"]) == mdp.absorbing == w.n_learnable


def test_too_large_an_export_is_refused_with_its_size(tmp_path, default_world):
    need = dense_nbytes(default_world)
    assert need == 169 * 4 * 169 * 8
    with pytest.raises(OrlError, match=f"array of {need} bytes, more than the 1000 bytes"):
        write_export(
            tmp_path / "x.npz",
            default_world,
            default_world.true_outcome_probs,
            "npz",
            max_bytes=1000,
        )
    assert not (tmp_path / "x.npz").exists()
    dense_mdp(default_world, default_world.true_outcome_probs, max_bytes=need)  # exactly fits


# --- the CLI --------------------------------------------------------------------------------
def test_export_help_states_the_size_limit():
    res = ok("export", "--help")
    text = " ".join(res.stdout.split())
    assert "Example: orl export" in text and "--max-bytes" in text and "refused" in text


def test_export_cli_of_a_fitted_model(tmp_path, saved_dataset):
    ds, d = saved_dataset
    model = tmp_path / "m.parquet"
    ok("fit", d, "--method", "Sim(fixed)", "--out", model)
    out = tmp_path / "qe.npz"
    res = ok("export", d, "--model", model, "--to", "quantecon", "--out", out, "--json")
    info = json.loads(res.stdout)
    n, start = ds.world.n_learnable, int(ds.world.learnable_index[ds.world.start])
    expected = {"format": "quantecon", "states": n + 1, "absorbing": n, "start": start}
    assert info == {**expected, "out": str(out)}
    f = read_export(out)
    assert f["meta"]["method"] == "Sim(fixed)" and f["meta"]["model"] == str(model)
    probs = fit_dataset(load_dataset(d), "Sim(fixed)", seed=0)[0]
    res = solve(f["R"], f["Q"], f["beta"])
    assert res.v[info["start"]] == pytest.approx(
        plan_policy(ds.world, probs).start_value, abs=1e-10
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--to", "matlab"], "unknown export format 'matlab': use one of quantecon, mdptoolbox"),
        (["--to", "npz", "--max-bytes", "10"], "bytes, more than the 10 bytes allowed"),
    ],
)
def test_export_cli_errors_write_nothing(tmp_path, saved_dataset, args, message):
    _, d = saved_dataset
    out = tmp_path / "x.npz"
    res = run("export", d, "--out", out, *args)
    assert res.exit_code == 2 and message in res.stderr and "Traceback" not in res.stderr
    assert not out.exists() and not list(tmp_path.glob(".x.npz*"))


def test_plan_and_export_of_a_terrain_world_dataset_agree(tmp_path):
    from helpers import TINY_TERRAINS

    world_file = tmp_path / "t.toml"
    world_file.write_text(TINY_TERRAINS)
    d, model = tmp_path / "ds", tmp_path / "m.parquet"
    ok("data", "--world", world_file, "--out", d, "-n", "80", "--seed", "3")
    ok("fit", d, "--method", "Comp(2)", "--out", model)
    png = tmp_path / "p.png"
    plan = json.loads(
        ok(
            "plan", d, "--model", model, "--out", tmp_path / "p.parquet", "--png", png, "--json"
        ).stdout
    )
    out = tmp_path / "tb.npz"
    ok("export", d, "--model", model, "--to", "mdptoolbox", "--out", out)
    f = read_export(out)
    P, R = f["P"], f["R"]
    Q = np.moveaxis(P, 0, 1)  # back to (S, A, S)
    res = solve(R, Q, f["discount"])
    assert res.v[int(f["start"])] == pytest.approx(plan["model_value"], abs=1e-10)
    true = dense_mdp(load_dataset(d).world, load_dataset(d).world.true_outcome_probs)
    v = DiscreteDP(true.R, true.Q, true.gamma).evaluate_policy(res.sigma)
    assert v[true.start] == pytest.approx(plan["value"], abs=1e-9)
    assert png.stat().st_size > 5000


# --- a dataset's own truth and rewards (orl eval's rules) -------------------------------------
@pytest.fixture
def own_truth(tmp_path, default_world):
    """Data of other dynamics (fail 0.5) with its truth.parquet, and a reward column paying
    twice the world's rewards: planning must use the truth and the estimated rewards."""
    from orl_cli.datasets.dataset import Dataset, save_dataset
    from orl_cli.datasets.modelfile import write_model
    from orl_cli.world.worlds import World

    w = default_world
    other = World(w.layout, fail_slippery=0.5, fail_normal=0.5)
    ds = sample_dataset(other, 400, 5)
    li = w.learnable_index[ds.states]
    paid = 2 * w.outcome_rewards[li, ds.actions, w.outcome_of(ds.states, ds.next_states)]
    fields = ("states", "actions", "next_states", "observations", "regions")
    mine = Dataset(w, *(getattr(ds, k) for k in fields), paid)
    d = save_dataset(mine, tmp_path / "own")
    write_model(d / "truth.parquet", w, other.true_outcome_probs, "truth", {})
    return d, other.true_outcome_probs


def test_plan_and_export_use_the_datasets_truth_and_rewards(tmp_path, own_truth):
    from orl_cli.planning.rewards import RewardsImputedWarning, estimate_rewards

    d, truth = own_truth
    ds = load_dataset(d)
    with pytest.warns(RewardsImputedWarning, match="no transition entered"):
        w, rewards = ds.world, estimate_rewards(ds)
    assert not np.allclose(rewards, w.outcome_rewards)
    plan = ("plan", d, "--model", "true", "--json")
    known = json.loads(ok(*plan, "--out", tmp_path / "w.parquet").stdout)
    assert known["rewards"] == "the world's"  # a reward column alone changes nothing
    res = ok(*plan, "--out", tmp_path / "p.parquet", "--rewards", "data")
    info = json.loads(res.stdout)
    assert info["truth"].endswith("truth.parquet") and info["rewards"] == "estimated from the data"
    want = plan_policy(w, truth, rewards=rewards)
    np.testing.assert_array_equal(read_policy(tmp_path / "p.parquet", w).actions, want.actions)
    assert info["model_value"] == pytest.approx(want.start_value, rel=1e-12)
    assert info["value"] == pytest.approx(
        policy_value(w, truth, truth=truth, rewards=rewards), rel=1e-12
    )
    ev = json.loads(ok("eval", d, "--model", "true", "--rewards", "data", "--json").stdout)
    assert ev["policy"] == want.action_names() and ev["value"] == pytest.approx(info["value"])
    out = tmp_path / "qe.npz"
    ok("export", d, "--model", "true", "--to", "quantecon", "--out", out, "--rewards", "data")
    f = read_export(out)
    np.testing.assert_allclose(f["R"], dense_mdp(w, truth, rewards=rewards).R, atol=1e-15)
    np.testing.assert_allclose(f["Q"], dense_mdp(w, truth).Q, atol=1e-15)
    assert f["meta"]["rewards"] == "estimated from the data"
    assert solve(f["R"], f["Q"], f["beta"]).v[int(f["start"])] == pytest.approx(
        info["model_value"], abs=1e-10
    )


def test_plan_without_a_truth_reports_the_value_under_the_model(tmp_path, own_truth):
    d, _ = own_truth
    model = tmp_path / "m.parquet"
    ok("fit", d, "-m", "Comp(1)", "--out", model)
    args = ("--model", model, "--out", tmp_path / "p.parquet", "--truth", "none")
    info = json.loads(ok("plan", d, *args, "--json").stdout)
    assert info["value"] is None and info["truth"] == "none" and np.isfinite(info["model_value"])
    assert "no true model known" in ok("plan", d, *args).stdout
    res = run("export", d, "--model", "true", "--truth", "none", "--to", "npz", "--out", "x.npz")
    assert res.exit_code == 2 and "--model true needs a truth" in res.stderr
