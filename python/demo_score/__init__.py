"""demo-score from Python: Demo-SCORE curation of robot demonstrations.

Demo-SCORE (Chen, Lessing, Liu, Finn, 2025) trains small classifiers of
"state from a successful rollout" on the rollouts of a policy's early
checkpoints, picks one by cross-validation on the last checkpoint's rollouts,
scores every demo, and keeps those above the threshold γ.

Two ways in, one result:

>>> import demo_score
>>> c = demo_score.curate(demos="demos/", rollouts=["ckpt1/", "ckpt2/", "ckpt3/"])
>>> c.scores.head()            # per-demo scores, keep flags, lengths (pandas)
>>> c.gamma, c.chosen, c.verdict

and, for data in no format demo-score reads, arrays (frames × dims):

>>> c = demo_score.curate(demos=[d0, d1, ...],
...                       rollouts=[[r0, r1, ...], [r0, ...], [r0, ...]],
...                       success=[[1, 0, ...], [0.7, ...], [...]])

Options are the CLI's ``curate`` flags with ``_`` for ``-`` (``lr=3e-4``,
``hidden=[8, 8]``, ``select="auc"``, ``epochs=500``, ``seed=1``). ``out=PATH``
writes the same output folder as ``demo-score curate --out PATH``.

Errors raise :class:`BadInputError` (bad input or option: the message names the
file, episode and field, as the CLI prints it) or :class:`DemoScoreError`.
"""

from __future__ import annotations

from ._curation import Candidate, Chosen, Curation, NoSignalWarning, curate
from ._native import BadInputError, DemoScoreError, NoSignalError

__all__ = [
    "curate",
    "Curation",
    "Chosen",
    "Candidate",
    "DemoScoreError",
    "BadInputError",
    "NoSignalError",
    "NoSignalWarning",
]
__version__ = "0.1.0"
