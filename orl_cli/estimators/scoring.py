"""Scorers for scikit-learn's model selection (``GridSearchCV(scoring=...)``).

The default scoring of every estimator (``scoring=None``) is its ``score``, the mean held-out
log-likelihood, which is minus scikit-learn's log loss: model selection needs nothing else.
``scoring="neg_log_loss"`` itself fails (NaN with a warning) whenever a test fold lacks one of
the 9 outcomes, as in a grid world, where diagonal moves never happen: scikit-learn's
``log_loss`` infers the labels from the fold's ``y``, and the string scorer cannot pass them
(scikit-learn issues #9144, #15389). ``neg_log_loss`` below names the 9 outcomes.
"""

from __future__ import annotations

import numpy as np
from sklearn.metrics import log_loss, make_scorer

from orl_cli.world.terrains import N_OUTCOMES

neg_log_loss = make_scorer(
    log_loss,
    greater_is_better=False,
    response_method="predict_proba",
    labels=np.arange(N_OUTCOMES),
)
