"""`curate` and its result, `Curation`: the Python face of `demo_score._native`.

The native module runs the CLI's own curation (same checks, errors and output
folder) and returns `scores.json`'s typed contents as text plus numpy arrays;
this module turns them into DataFrames and small dataclasses.
"""

from __future__ import annotations

import json
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np
import pandas as pd

from . import _native
from ._native import BadInputError

PathLike = Union[str, "os.PathLike[str]"]
ProgressFn = Callable[[int, int, int, float], None]


class NoSignalWarning(UserWarning):
    """The chosen classifier has no signal: its keep set is noise around γ."""


@dataclass(frozen=True)
class Chosen:
    """The (checkpoint, epoch) cross-validation chose."""

    checkpoint: int
    """Index of the training rollout set (checkpoint order)."""
    name: str
    """The rollout set's name (its path, or ``rollouts[k]`` for arrays)."""
    epoch: int
    """1-based epoch."""
    held_out_loss: float
    """Held-out BCE at that epoch."""
    held_out_auc: Optional[float]
    """Held-out AUROC at that epoch (None where undefined)."""


@dataclass(frozen=True)
class Candidate:
    """One candidate classifier (one training checkpoint) and how it did."""

    checkpoint: int
    name: str
    train_rollouts: int
    train_successes: int
    best_epoch: int
    best_held_out_loss: float
    best_held_out_auc: Optional[float]
    best_held_out_skill: Optional[float]


@dataclass
class Curation:
    """The result of :func:`curate`.

    ``scores`` is the table to read first: one row per demo, in the input's
    order, with its score (mean success probability of its states), ``keep``
    (score above γ), length, strategy where the data has one, and how far it
    lies from the chosen classifier's rollouts (``extrapolated`` = mostly
    outside them, so its score is extrapolation).
    """

    scores: pd.DataFrame
    gamma: float
    chosen: Chosen
    candidates: list[Candidate]
    verdict: str
    """``informative``, ``weak`` or ``no signal`` (see ``signal``)."""
    signal: dict[str, Any]
    rollout_scores: pd.DataFrame
    """Successful rollouts: ``set``, ``episode``, ``score``, ``keep`` (kept ones join ``demos_plus_rollouts``)."""
    step_scores: list[np.ndarray]
    """Per demo, each frame's success probability."""
    loss_curves: pd.DataFrame
    """Held-out BCE per epoch (rows, 1-based) and candidate (columns)."""
    readiness: list[str]
    """The per-set rollout counts and advice printed before training."""
    summary: dict[str, Any]
    """Everything in ``scores.json``'s ``summary`` (options, coverage, per-strategy keep rates)."""
    out: Optional[Path]
    """The output folder written, or None."""
    elapsed_s: float
    kept_windows: Optional[pd.DataFrame] = field(default=None)
    """Chunk level only: the kept (episode, start, end) policy training windows."""
    scorers: Optional[pd.DataFrame] = field(default=None)
    """With ``scorer=`` other than ``"demo-score"`` or ``compare_scorers=True``: one row
    per scorer — ``scorer``, ``kept``, the held-out check (``held_out_auroc`` and its 90%
    interval ``held_out_low``/``held_out_high``), ``length_spearman``,
    ``agreement_with_demo_score``, ``decides``."""
    scorer_scores: Optional[pd.DataFrame] = field(default=None)
    """Per demo (input order): each compared scorer's ``<name>_score`` and ``<name>_keep``."""
    choice: Optional[str] = field(default=None)
    """Which scorer decided the keep set, and why (or why every demo was kept)."""

    @property
    def skill_curves(self) -> pd.DataFrame:
        """Held-out skill per epoch and candidate: 1 − BCE / the BCE of a constant at the
        held-out success rate (0 = no better than that constant)."""
        return 1.0 - self.loss_curves / float(self.signal["constant_bce"])

    @property
    def train_on(self) -> Optional[Path]:
        """The output folder to train on: ``out/demos``, the kept demos alone
        (recommended over ``demos_plus_rollouts``, the paper's kept demos + kept
        rollouts; docs/experiments.md). None when nothing was written."""
        name = self.summary.get("train_on")  # the folder's name, as scores.json writes it
        return self.out / name if (self.out is not None and name) else None

    @property
    def keep(self) -> np.ndarray:
        """Boolean keep flag per demo, in input order."""
        return self.scores["keep"].to_numpy(dtype=bool)

    @property
    def kept_episodes(self) -> list[int]:
        """``episode_index`` of every kept demo (the dataset's own indices)."""
        return self.scores.loc[self.scores["keep"], "episode_index"].tolist()

    def __repr__(self) -> str:
        kept = int(self.scores["keep"].sum())
        return (
            f"Curation(kept {kept} of {len(self.scores)} demos, γ = {self.gamma:.4f}, "
            f"chosen {self.chosen.name!r} at epoch {self.chosen.epoch}, verdict {self.verdict!r})"
        )


def _progress_printer() -> ProgressFn:
    """About ten lines per candidate on stderr."""

    def show(candidate: int, epoch: int, epochs: int, loss: float) -> None:
        step = max(1, epochs // 10)
        if epoch % step == 0 or epoch == epochs:
            sys.stderr.write(
                f"candidate {candidate}: epoch {epoch}/{epochs}  held-out BCE {loss:.4f}\n"
            )
            sys.stderr.flush()

    return show


def _as_states(a: Any, what: str) -> np.ndarray:
    x = np.asarray(a)
    if x.ndim != 2:
        raise BadInputError(
            f"{what}: expected a 2-D array (frames × dims), got shape {tuple(x.shape)}"
        )
    if not np.issubdtype(x.dtype, np.number) and x.dtype != np.bool_:
        raise BadInputError(f"{what}: expected numbers, got dtype {x.dtype}")
    return np.ascontiguousarray(x, dtype=np.float32)


def _as_labels(a: Any, n: int, what: str) -> list[float]:
    x = np.asarray(a, dtype=np.float64).reshape(-1)
    if x.shape[0] != n:
        raise BadInputError(f"{what}: {n} rollouts but {x.shape[0]} success labels")
    return [float(v) for v in x]


def _is_path(x: Any) -> bool:
    return isinstance(x, (str, os.PathLike))


def curate(
    demos: Union[PathLike, Sequence[Any]],
    rollouts: Sequence[Any],
    *,
    success: Optional[Sequence[Sequence[float]]] = None,
    val: Optional[Any] = None,
    val_success: Optional[Sequence[float]] = None,
    labels: Optional[Sequence[PathLike]] = None,
    success_reward: Optional[float] = None,
    demo_strategies: Optional[Sequence[Optional[str]]] = None,
    fps: Optional[float] = None,
    out: Optional[PathLike] = None,
    dry_run: bool = False,
    report: bool = False,
    require_signal: bool = False,
    progress: Union[bool, ProgressFn] = True,
    policy_probe: Optional[Any] = None,
    **options: Any,
) -> Curation:
    """Score every demo with Demo-SCORE and decide which to keep.

    On disk (LeRobot folder, robomimic ``.hdf5``, ALOHA folder — as the CLI):
        ``demos`` a path; ``rollouts`` one path per checkpoint in checkpoint
        order, the last held out for cross-validation unless ``val`` is given;
        ``labels`` one ``episode_index,success`` CSV per rollout set and
        ``success_reward`` as the CLI's ``--labels`` and ``--success-reward``.

    In memory:
        ``demos`` a list of arrays (frames × dims); ``rollouts`` a list (one per
        checkpoint) of lists of arrays; ``success`` the matching success labels
        (0/1, or soft labels in [0, 1]); optionally ``val`` / ``val_success`` as
        a held-out set, ``demo_strategies`` one label per demo (for per-strategy
        keep rates) and ``fps``. Errors name ``demos``, ``rollouts[k]``, the
        episode and the field ``observation.state``.

    ``out`` writes the output folder (``scores.json``, ``scores.csv``, the
    filtered ``demos/`` a trainer loads, plots) atomically; ``dry_run`` writes
    only the scores; ``report`` adds ``report.html`` (as ``curate --report``). ``require_signal`` raises :class:`NoSignalError` (writing
    nothing) when the chosen classifier has no signal; otherwise that case
    warns with :class:`NoSignalWarning`. ``progress``: True prints about ten
    lines per candidate on stderr, False nothing, or a callable
    ``(candidate, epoch, epochs, held_out_bce)``. ``policy_probe``: your base
    policy, for the scorers that read it (``scorer="policy_loss"`` or
    ``"gradient_similarity"``, and ``compare_scorers``): an object with
    ``frame_losses(dataset, episodes)`` returning one 1-D array per episode
    (its per-frame training loss) and ``gradients(dataset, episodes, prefix)``
    returning an episodes × d array (each episode's loss gradient over its
    first ``prefix`` frames, all when None, projected the same way on every
    call), where ``dataset`` is ``"demos"`` or ``"rollouts[k]"`` (the k-th set
    as given, ``val`` last). The CLI's ``curate --policy DIR`` does this for
    demo-score's own checkpoints. Every other keyword is a ``curate`` option
    (see the module docstring).
    """
    cb: Optional[ProgressFn]
    if progress is True:
        cb = _progress_printer()
    elif progress is False or progress is None:
        cb = None
    elif callable(progress):
        cb = progress
    else:
        raise BadInputError("progress: expected True, False or a callable")
    out_s = os.fspath(out) if out is not None else None
    common = dict(
        out=out_s,
        dry_run=dry_run,
        report=report,
        require_signal=require_signal,
        options=options,
        progress=cb,
        policy_probe=policy_probe,
    )
    if _is_path(demos):
        if success is not None or val_success is not None or demo_strategies is not None:
            raise BadInputError(
                "success, val_success and demo_strategies are for arrays; datasets on disk "
                "carry their labels (or give labels=[CSV, ...] or success_reward=R)"
            )
        if isinstance(rollouts, (str, os.PathLike)):
            rollouts = [rollouts]
        for i, r in enumerate(rollouts):
            if not _is_path(r):
                raise BadInputError(
                    f"rollouts[{i}]: demos is a path, so every rollout set must be a path too"
                )
        raw = _native.curate_paths(
            os.fspath(demos),
            [os.fspath(r) for r in rollouts],
            val=os.fspath(val) if val is not None else None,
            labels=[os.fspath(p) for p in (labels or [])],
            success_reward=success_reward,
            **common,
        )
    else:
        if labels or success_reward is not None:
            raise BadInputError("labels and success_reward are for datasets on disk; give success=")
        if success is None:
            raise BadInputError(
                "success: give each rollout set's success labels (one list per set)"
            )
        demo_arrays = [_as_states(d, f"demos[{i}]") for i, d in enumerate(demos)]
        sets = [list(s) for s in rollouts]
        labs = list(success)
        if val is not None:
            if val_success is None:
                raise BadInputError("val_success: give the held-out rollouts' success labels")
            sets.append(list(val))
            labs.append(val_success)
        if len(labs) != len(sets):
            raise BadInputError(
                f"success: {len(sets)} rollout sets but {len(labs)} lists of labels"
            )
        set_arrays = [
            [_as_states(e, f"rollouts[{k}][{i}]") for i, e in enumerate(s)]
            for k, s in enumerate(sets)
        ]
        set_labels = [
            _as_labels(l, len(s), f"success[{k}]") for k, (l, s) in enumerate(zip(labs, sets))
        ]
        raw = _native.curate_arrays(
            demo_arrays,
            set_arrays,
            set_labels,
            demo_strategies=list(demo_strategies) if demo_strategies is not None else None,
            val_given=val is not None,
            fps=fps,
            **common,
        )
    return _curation(raw)


def _curation(raw: dict[str, Any]) -> Curation:
    file = json.loads(raw["scores_json"])
    summary = file["summary"]
    scores = pd.DataFrame(file["demos"])
    if "strategy" in scores and scores["strategy"].isna().all():
        scores = scores.drop(columns="strategy")
    rollout_scores = pd.DataFrame(
        file["successful_rollouts"],
        columns=["set", "episode", "score", "keep", "distance_to_demos"],
    )
    curves = {name: pd.Series(c, index=range(1, len(c) + 1)) for name, c in raw["loss_curves"]}
    loss_curves = pd.DataFrame(curves)
    loss_curves.index.name = "epoch"
    ch = summary["chosen"]
    chosen = Chosen(
        checkpoint=ch["checkpoint"],
        name=ch["name"],
        epoch=ch["epoch"],
        held_out_loss=ch["held_out_loss"],
        held_out_auc=ch.get("held_out_auc"),
    )
    candidates = [
        Candidate(
            checkpoint=c["checkpoint"],
            name=c["name"],
            train_rollouts=c["train_rollouts"],
            train_successes=c["train_successes"],
            best_epoch=c["best_epoch"],
            best_held_out_loss=c["best_held_out_loss"],
            best_held_out_auc=c.get("best_held_out_auc"),
            best_held_out_skill=c.get("best_held_out_skill"),
        )
        for c in summary["candidates"]
    ]
    signal = summary.get("signal") or {}
    verdict = str(signal.get("verdict", "unknown")).replace("-", " ")
    windows = file.get("kept_windows")
    result = Curation(
        scores=scores,
        gamma=float(summary["gamma"]),
        chosen=chosen,
        candidates=candidates,
        verdict=verdict,
        signal=signal,
        rollout_scores=rollout_scores,
        step_scores=list(raw["step_scores"]),
        loss_curves=loss_curves,
        readiness=list(raw["readiness"]),
        summary=summary,
        out=Path(raw["out"]) if raw["out"] is not None else None,
        elapsed_s=float(raw["elapsed_s"]),
        kept_windows=(
            pd.DataFrame(windows, columns=["episode_index", "start", "end"])
            if windows is not None
            else None
        ),
    )
    comp = summary.get("scorers")
    if comp is not None:
        result.choice = comp["reason"]
        result.scorers = pd.DataFrame(
            [
                {
                    "scorer": c["scorer"],
                    "kept": c["demos_kept"],
                    "held_out_auroc": (c.get("held_out") or {}).get("auroc"),
                    "held_out_low": ((c.get("held_out") or {}).get("auroc_ci90") or [None, None])[0],
                    "held_out_high": ((c.get("held_out") or {}).get("auroc_ci90") or [None, None])[1],
                    "length_spearman": c.get("length_spearman"),
                    "agreement_with_demo_score": c.get("agreement_with_demo_score"),
                    "decides": c["scorer"] == comp["chosen"] and not comp["kept_all"],
                }
                for c in comp["scorers"]
            ]
        )
        columns = {}
        for c in file["scorers"]["scorers"]:
            name = c["scorer"].replace("-", "_")
            columns[f"{name}_score"] = c["scores"]
            columns[f"{name}_keep"] = c["keep"]
        result.scorer_scores = pd.DataFrame(columns)
    if summary.get("kept_all_for_no_signal"):
        warnings.warn(
            f"the deciding signal is not informative (verdict {verdict!r}), so every demo is kept "
            "(on_no_signal='threshold' keeps the demos above γ regardless)",
            NoSignalWarning,
            stacklevel=3,
        )
    elif verdict == "no signal":
        warnings.warn(
            "the chosen classifier has no signal: its keep set is noise around γ "
            "(more rollouts per checkpoint, or checkpoints with both outcomes, give it "
            "something to learn)",
            NoSignalWarning,
            stacklevel=3,
        )
    for w in filter(None, [summary.get("warning")]):
        warnings.warn(w, UserWarning, stacklevel=3)
    return result
