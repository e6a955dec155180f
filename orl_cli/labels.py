"""The paper's method labels, the forms ``parse_method`` accepts (estimators/methods.py), and
the order tables and figures list methods in.

Kept apart from the estimators, which import scikit-learn (about 1.5 s), so that the CLI's
``--help`` and the reports can name the methods without loading them.
"""

VALID_FORMS = (
    "Single task, Comp(1), Comp(2), Comp(3), Comp(CV), Comp(M=2, reg=0.1), "
    "Comp(M=2, gating=naive-bayes), Comp(CV, folds=3, M=1..4, reg=[0.01, 1]), "
    "Sim(fixed), Sim(CV), Sim(sigma=3), Sim(CV, sigma=[1, 2, 4]), Comp-post(2), Comp-post(CV)"
)
PAPER_ORDER = ("Comp(1)", "Comp(2)", "Comp(3)", "Comp(CV)", "Sim(fixed)", "Sim(CV)", "Single task")


def params_text(params: dict) -> str:
    """Chosen parameters as ``M=2, reg=0.001, gating=softmax`` (numbers as %g)."""
    return ", ".join(
        f"{k}={v:g}" if isinstance(v, int | float) else f"{k}={v}" for k, v in params.items()
    )


TRUE_MODEL = "True model"  # an online agent that knows the dynamics (online.py): no fit
