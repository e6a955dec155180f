"""The paper's method labels and the forms ``parse_method`` accepts (estimators/methods.py).

Kept apart from the estimators, which import scikit-learn (about 1.5 s), so that the CLI's
``--help`` and the reports can name the methods without loading them.
"""

VALID_FORMS = (
    "Single task, Comp(1), Comp(2), Comp(3), Comp(CV), Comp(M=2, reg=0.1), "
    "Sim(fixed), Sim(CV), Sim(sigma=3), Comp-post(2), Comp-post(CV)"
)
PAPER_ORDER = ("Comp(1)", "Comp(2)", "Comp(3)", "Comp(CV)", "Sim(fixed)", "Sim(CV)", "Single task")
