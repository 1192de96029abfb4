"""The Python package against known answers and against the CLI.

The data: demos of two strategies ("low" states near y = -1, "high" near
y = +1) and rollouts of three checkpoints in which "high" rollouts mostly
succeed and "low" ones mostly fail, so a working Demo-SCORE keeps the "high"
demos and drops the "low" ones. Tiny: a curation takes about a second.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

import demo_score
from demo_score import BadInputError, NoSignalError, NoSignalWarning

FAST = dict(epochs=150, lr=3e-3, batch=256, progress=False)
LEN = 25
DIMS = 3


def trajectory(rng: np.random.Generator, high: bool) -> np.ndarray:
    t = np.linspace(0.0, 1.0, LEN)[:, None]
    side = 1.0 if high else -1.0
    base = np.hstack([t, side * np.sin(np.pi * t), 0.3 * t])
    return (base + rng.normal(scale=0.15, size=(LEN, DIMS))).astype(np.float32)


def make_data(seed: int = 0):
    rng = np.random.default_rng(seed)
    strategies = ["high"] * 20 + ["low"] * 20
    demos = [trajectory(rng, s == "high") for s in strategies]
    sets, labels = [], []
    for _ in range(3):
        eps, lab = [], []
        for i in range(40):
            high = i % 2 == 0
            eps.append(trajectory(rng, high))
            lab.append(float(rng.random() < (0.9 if high else 0.1)))
        sets.append(eps)
        labels.append(lab)
    return demos, strategies, sets, labels


def write_robomimic(path: Path, episodes, success=None) -> None:
    """A robomimic file as robomimic's own scripts lay it out."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        total = 0
        for i, x in enumerate(episodes):
            g = data.create_group(f"demo_{i}")
            n = x.shape[0]
            g.create_dataset("actions", data=np.zeros((n, 2)))
            g.create_dataset("obs/object", data=x)
            r = np.zeros(n)
            if success is not None and success[i] >= 0.5:
                r[-1] = 1.0
            g.create_dataset("rewards", data=r)
            g.create_dataset("dones", data=np.eye(1, n, n - 1, dtype=np.int64)[0])
            g.attrs["num_samples"] = n
            total += n
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps({"env_name": "Synthetic", "type": 1, "env_kwargs": {}})


@pytest.fixture(scope="module")
def on_disk(tmp_path_factory):
    demos, _, sets, labels = make_data()
    d = tmp_path_factory.mktemp("data")
    write_robomimic(d / "demos.hdf5", demos)
    paths = []
    for k, (eps, lab) in enumerate(zip(sets, labels)):
        p = d / f"ckpt{k}.hdf5"
        write_robomimic(p, eps, lab)
        paths.append(p)
    return d, d / "demos.hdf5", paths


def keep_rate(c: demo_score.Curation, strategies, name: str) -> float:
    keep = c.keep
    sel = [i for i, s in enumerate(strategies) if s == name]
    return float(np.mean(keep[sel]))


def test_arrays_keep_the_reliable_strategy():
    demos, strategies, sets, labels = make_data()
    c = demo_score.curate(demos, sets, success=labels, demo_strategies=strategies, **FAST)
    assert isinstance(c.scores, pd.DataFrame)
    assert list(c.scores.columns[:4]) == ["episode_index", "length", "score", "keep"]
    assert len(c.scores) == 40 and (c.scores["length"] == LEN).all()
    assert keep_rate(c, strategies, "high") >= 0.9, c.scores
    assert keep_rate(c, strategies, "low") <= 0.1, c.scores
    assert 0.0 < c.gamma < 1.0
    assert c.verdict == "informative", c.signal
    assert c.chosen.checkpoint in (0, 1) and c.chosen.name.startswith("rollouts[")
    assert len(c.candidates) == 2
    assert list(c.loss_curves.columns) == [x.name for x in c.candidates]
    assert len(c.loss_curves) == 150
    best = c.candidates[c.chosen.checkpoint]
    assert np.isclose(c.skill_curves[best.name][best.best_epoch], best.best_held_out_skill)
    assert len(c.step_scores) == 40 and c.step_scores[0].shape == (LEN,)
    # A demo's score is its states' mean probability.
    assert np.isclose(c.step_scores[3].mean(), c.scores["score"][3], atol=1e-5)
    assert c.summary["demos_per_strategy"]["high"]["kept"] == int(c.keep[:20].sum())
    assert set(c.rollout_scores.columns) >= {"set", "episode", "score", "keep"}


def test_same_seed_same_result_and_seeds_differ():
    demos, _, sets, labels = make_data()
    a = demo_score.curate(demos, sets, success=labels, seed=3, **FAST)
    b = demo_score.curate(demos, sets, success=labels, seed=3, **FAST)
    other = demo_score.curate(demos, sets, success=labels, seed=4, **FAST)
    pd.testing.assert_frame_equal(a.scores, b.scores)
    assert a.gamma == b.gamma
    assert not np.allclose(a.scores["score"], other.scores["score"])


def test_soft_labels_and_explicit_val():
    demos, _, sets, labels = make_data()
    soft = [[0.8 * l + 0.1 for l in lab] for lab in labels]
    c = demo_score.curate(
        demos, sets[:2], success=soft[:2], val=sets[2], val_success=soft[2], **FAST
    )
    assert len(c.candidates) == 2
    assert c.keep[:20].mean() > c.keep[20:].mean()


def test_progress_callback_sees_every_epoch_of_every_candidate():
    demos, _, sets, labels = make_data()
    seen = []
    with pytest.warns(NoSignalWarning):  # 20 epochs learn nothing yet
        demo_score.curate(
            demos, sets, success=labels, epochs=20, lr=1e-4, progress=lambda *a: seen.append(a)
        )
    assert sorted({(c, e) for c, e, _, _ in seen}) == [(c, e) for c in (0, 1) for e in range(1, 21)]
    assert all(n == 20 and np.isfinite(l) for _, _, n, l in seen)


def test_bad_arrays_name_the_set_episode_and_field():
    demos, _, sets, labels = make_data()
    broken = [list(s) for s in sets]
    broken[1][4] = broken[1][4].copy()
    broken[1][4][7, 2] = np.nan
    with pytest.raises(BadInputError, match=r"rollouts\[1\], episode 4, field 'observation.state'.*non-finite"):
        demo_score.curate(demos, broken, success=labels, **FAST)
    narrow = [list(s) for s in sets]
    narrow[2][0] = narrow[2][0][:, :2]
    with pytest.raises(BadInputError, match=r"rollouts\[2\], episode 0.*2 dims per frame, but the first demo has 3"):
        demo_score.curate(demos, narrow, success=labels, **FAST)
    with pytest.raises(BadInputError, match=r"success\[0\]: 40 rollouts but 39"):
        demo_score.curate(demos, sets, success=[labels[0][:39]] + labels[1:], **FAST)
    with pytest.raises(BadInputError, match=r"demos\[0\]: expected a 2-D array"):
        demo_score.curate([demos[0][0]] + demos[1:], sets, success=labels, **FAST)
    bad = [list(l) for l in labels]
    bad[0][0] = 1.5
    with pytest.raises(BadInputError, match=r"rollouts\[0\], episode 0, field 'success'.*outside \[0, 1\]"):
        demo_score.curate(demos, sets, success=bad, **FAST)


def test_bad_options_raise_the_cli_messages():
    demos, _, sets, labels = make_data()
    with pytest.raises(BadInputError, match=r"--lr: must be positive"):
        demo_score.curate(demos, sets, success=labels, lr=-1.0, progress=False)
    with pytest.raises(BadInputError, match=r"option 'learning_rate': unknown"):
        demo_score.curate(demos, sets, success=labels, learning_rate=1.0, progress=False)
    with pytest.raises(BadInputError, match=r"option 'select': expected 'loss', 'auc' or 'loss-refit'"):
        demo_score.curate(demos, sets, success=labels, select="best", progress=False)
    with pytest.raises(BadInputError, match=r"--classifier: the trajectory classifier needs LibTorch"):
        demo_score.curate(demos, sets, success=labels, classifier="trajectory", progress=False)
    # Only failures in a set: the engine's own message.
    with pytest.raises(BadInputError, match=r"has only failures"):
        demo_score.curate(demos, sets, success=[[0.0] * 40] + labels[1:], **FAST)


def test_no_signal_warns_and_require_signal_raises(tmp_path):
    # Labels that ignore the states (coin flips; seed 1's draw happens to
    # look "weak", as one in ten such draws should at a 90% interval).
    rng = np.random.default_rng(2)
    demos, _, sets, _ = make_data()
    coin = [[float(rng.random() < 0.5) for _ in s] for s in sets]
    with pytest.warns(NoSignalWarning):
        c = demo_score.curate(demos, sets, success=coin, **FAST)
    assert c.verdict == "no signal"
    with pytest.raises(NoSignalError):
        demo_score.curate(demos, sets, success=coin, out=tmp_path / "o", require_signal=True, **FAST)
    assert not (tmp_path / "o").exists()


def test_arrays_out_writes_the_cli_folder(tmp_path):
    demos, strategies, sets, labels = make_data()
    c = demo_score.curate(
        demos, sets, success=labels, demo_strategies=strategies, out=tmp_path / "o", fps=20.0, **FAST
    )
    o = tmp_path / "o"
    assert c.out == o
    for f in ["scores.json", "scores.csv", "step_scores.parquet", "weights.parquet", "loss_curves.csv"]:
        assert (o / f).is_file(), f
    on_disk = json.loads((o / "scores.json").read_text())
    assert [r["keep"] for r in on_disk["demos"]] == c.keep.tolist()
    csv = pd.read_csv(o / "scores.csv")
    assert csv["keep"].tolist() == c.keep.tolist()
    info = json.loads((o / "demos" / "meta" / "info.json").read_text())
    assert info["total_episodes"] == int(c.keep.sum())
    assert info["fps"] == 20
    # What to train on: the kept demos alone.
    assert c.train_on == o / "demos" and on_disk["summary"]["train_on"] == "demos"


def test_paths_match_the_cli(on_disk, tmp_path):
    """The package and `demo-score curate` give the same scores.json."""
    d, demos, rollouts = on_disk
    opts = ["--features", "obs/object", "--epochs", "150", "--lr", "0.003", "--batch", "256"]
    c = demo_score.curate(
        demos, rollouts, success_reward=1.0, features=["obs/object"], out=tmp_path / "py", **FAST
    )
    assert c.keep[:20].mean() >= 0.9 and c.keep[20:].mean() <= 0.1
    assert c.chosen.name == str(rollouts[c.chosen.checkpoint])
    # The filtered robomimic file holds exactly the kept demos.
    with h5py.File(tmp_path / "py" / "demos" / "demos.hdf5") as f:
        assert len(f["data"]) == int(c.keep.sum())
    binary = os.environ.get("DEMO_SCORE_BIN")
    if not binary:
        pytest.skip("DEMO_SCORE_BIN not set (make test-python sets it)")
    cmd = [binary, "curate", "--demos", str(demos), "--success-reward", "1", "--out", str(tmp_path / "cli")]
    for r in rollouts:
        cmd += ["--rollouts", str(r)]
    subprocess.run(cmd + opts, check=True, capture_output=True)
    py = json.loads((tmp_path / "py" / "scores.json").read_text())
    cli = json.loads((tmp_path / "cli" / "scores.json").read_text())
    assert py["demos"] == cli["demos"]
    assert py["summary"]["gamma"] == cli["summary"]["gamma"]
    assert py["summary"]["chosen"] == cli["summary"]["chosen"]


def test_path_errors_are_the_cli_errors(on_disk, tmp_path):
    d, demos, rollouts = on_disk
    with pytest.raises(BadInputError, match=r"episode 0, field 'success'.*no success label"):
        demo_score.curate(demos, rollouts, features="obs/object", **FAST)
    with pytest.raises(BadInputError, match=r"--out.*--demos"):
        demo_score.curate(demos, rollouts, success_reward=1.0, out=demos, **FAST)
    assert demos.is_file()
    with pytest.raises(BadInputError, match=r"same rollout set"):
        demo_score.curate(demos, [rollouts[0], rollouts[0]], success_reward=1.0, **FAST)
    with pytest.raises(BadInputError, match=str(d / "missing")):
        demo_score.curate(d / "missing", rollouts, success_reward=1.0, **FAST)
    with pytest.raises(BadInputError, match=r"rollouts\[1\]: demos is a path"):
        demo_score.curate(demos, [rollouts[0], [np.zeros((3, 3))]], **FAST)


def test_labels_csv_override(on_disk, tmp_path):
    d, demos, rollouts = on_disk
    csvs = []
    for k, r in enumerate(rollouts):
        with h5py.File(r) as f:
            lab = [int(f[f"data/demo_{i}/rewards"][-1] >= 1) for i in range(len(f["data"]))]
        p = tmp_path / f"labels{k}.csv"
        pd.DataFrame({"episode_index": range(len(lab)), "success": lab}).to_csv(p, index=False)
        csvs.append(p)
    a = demo_score.curate(demos, rollouts, labels=csvs, features="obs/object", **FAST)
    b = demo_score.curate(demos, rollouts, success_reward=1.0, features="obs/object", **FAST)
    pd.testing.assert_frame_equal(a.scores, b.scores)


def test_report_from_python(tmp_path):
    demos, strategies, sets, labels = make_data()
    c = demo_score.curate(
        demos, sets, success=labels, demo_strategies=strategies, out=tmp_path / "o", report=True, **FAST
    )
    html = (tmp_path / "o" / "report.html").read_text()
    assert html.count("<svg") == 6 and "Demos ranked by score" in html
    assert html.count('<tr class="kept">') == int(c.keep.sum())
    with pytest.raises(BadInputError, match=r"report: .*give out=PATH"):
        demo_score.curate(demos, sets, success=labels, report=True, **FAST)


def test_stability_reports_how_much_of_the_keep_set_survives():
    demos, strategies, sets, labels = make_data()
    c = demo_score.curate(demos, sets, success=labels, demo_strategies=strategies,
                          stability=3, **FAST)
    st = c.summary["stability"]
    assert st["draws"] == 3 and st["fraction"] == pytest.approx(0.8)
    assert len(st["keep_frequency"]) == 40 and len(st["verdicts"]) == 3
    assert st["stable"] and st["agreement"] >= 0.9, st
    assert set(st["keep_rate_per_strategy"]) == {"high", "low"}
    assert "stability" not in demo_score.curate(demos, sets, success=labels, **FAST).summary
    with pytest.raises(demo_score.BadInputError, match="--stability-fraction"):
        demo_score.curate(demos, sets, success=labels, stability=2, stability_fraction=1.5, **FAST)


def test_scorers_side_by_side_and_a_named_scorer_decides():
    demos, strategies, sets, labels = make_data()
    c = demo_score.curate(
        demos, sets, success=labels, demo_strategies=strategies, scorer="auto", bags=3, **FAST
    )
    assert list(c.scorers["scorer"])[:3] == ["demo-score", "bagged", "rollout-similarity"]
    assert c.choice.startswith("auto:")
    assert int(c.scorers["decides"].sum()) == 1
    assert len(c.scorer_scores) == len(c.scores)
    r = demo_score.curate(
        demos, sets, success=labels, scorer="rollout_similarity", **FAST
    )
    assert (r.keep == r.scorer_scores["rollout_similarity_keep"].to_numpy()).all()
    with pytest.raises(BadInputError, match=r"option 'scorer'"):
        demo_score.curate(demos, sets, success=labels, scorer="best", **FAST)
    # Bagging over the informative bags, each on 80% of the rollouts.
    b = demo_score.curate(
        demos, sets, success=labels, scorer="bagged", bags=3, bag_pool="informative",
        bag_fraction=0.8, bag_keep_frequency=0.9, **FAST
    )
    assert b.summary["options"]["bag_pool"] == "informative"
    assert b.summary["options"]["bag_fraction"] == pytest.approx(0.8)
    with pytest.raises(BadInputError, match=r"option 'bag_pool'"):
        demo_score.curate(demos, sets, success=labels, bag_pool="some", **FAST)


class LinearProbe:
    """A user's own base policy behind ``policy_probe``: a linear policy
    predicting each frame's step to the next from [state, 1], fitted by least
    squares on the demos; its loss and gradient are exact."""

    def __init__(self, demos, sets):
        self.data = {"demos": demos, **{f"rollouts[{k}]": s for k, s in enumerate(sets)}}
        self.calls = []
        x, y = zip(*(self._rows(d) for d in demos))
        self.w, *_ = np.linalg.lstsq(np.vstack(x), np.vstack(y), rcond=None)

    @staticmethod
    def _rows(ep):
        x = np.hstack([ep, np.ones((len(ep), 1))])
        y = np.vstack([ep[1:] - ep[:-1], np.zeros((1, ep.shape[1]))])
        return x, y

    def frame_losses(self, dataset, episodes):
        self.calls.append(("frame_losses", dataset, None))
        out = []
        for e in episodes:
            x, y = self._rows(self.data[dataset][e])
            out.append(((y - x @ self.w) ** 2).sum(axis=1))
        return out

    def gradients(self, dataset, episodes, prefix):
        self.calls.append(("gradients", dataset, prefix))
        out = []
        for e in episodes:
            x, y = self._rows(self.data[dataset][e])
            n = len(x) if prefix is None else min(prefix, len(x))
            r = (y - x @ self.w)[:n]
            out.append((-2.0 * x[:n].T @ r / n).ravel())
        return np.array(out)


def test_the_users_own_policy_probe_feeds_the_policy_scorers():
    demos, strategies, sets, labels = make_data()
    probe = LinearProbe(demos, sets)
    c = demo_score.curate(
        demos, sets, success=labels, demo_strategies=strategies, scorer="auto",
        bags=3, policy_probe=probe, **FAST
    )
    names = list(c.scorers["scorer"])
    assert "policy-loss" in names and "gradient-similarity" in names, names
    # Only mutual-info is skipped: arrays carry no actions.
    assert [s for s, _ in c.summary["scorers"]["skipped"]] == ["mutual-info"]
    assert {"policy_loss_score", "gradient_similarity_keep"} <= set(c.scorer_scores.columns)
    asked = {(m, d) for m, d, _ in probe.calls}
    assert ("frame_losses", "demos") in asked and ("gradients", "rollouts[0]") in asked
    # The held-out set (the last) is asked for its first frames only.
    assert any(m == "gradients" and d == "rollouts[2]" and p == LEN for m, d, p in probe.calls)
    g = demo_score.curate(
        demos, sets, success=labels, scorer="gradient_similarity", policy_probe=probe, **FAST
    )
    assert (g.keep == g.scorer_scores["gradient_similarity_keep"].to_numpy()).all()
    # Without a probe the policy scorers are skipped, saying what they need;
    # asked for by name, that is an error.
    c = demo_score.curate(demos, sets, success=labels, compare_scorers=True, bags=3, **FAST)
    assert [s for s, _ in c.summary["scorers"]["skipped"]][-2:] == ["policy-loss", "gradient-similarity"]
    with pytest.raises(demo_score.DemoScoreError, match="--policy"):
        demo_score.curate(demos, sets, success=labels, scorer="policy_loss", **FAST)

    class Broken(LinearProbe):
        def frame_losses(self, dataset, episodes):
            return [x[:-1] for x in super().frame_losses(dataset, episodes)]

    with pytest.raises(demo_score.DemoScoreError, match=r"policy_probe.frame_losses.*demos episode 0"):
        demo_score.curate(demos, sets, success=labels, scorer="policy_loss",
                          policy_probe=Broken(demos, sets), **FAST)
