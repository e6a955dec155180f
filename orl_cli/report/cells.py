"""A report's table and its cells, shared by every table kind and every renderer."""

from __future__ import annotations

from dataclasses import dataclass, field

METRIC_TEXT = {
    "kl": "KL divergence of the estimated transition model from the true one (lower is better)",
    "value": "value from S of the policy planned on the estimated model (higher is better)",
}


# --- tables --------------------------------------------------------------------------------
@dataclass
class Cell:
    """One method at one N: mean ± std over its runs, bolding, CI, the paper's figure."""

    mean: float
    std: float
    count: int
    bold: bool = False
    best: bool = False
    p_value: float | None = None  # against the column's best (None: the best or untested)
    p_adjusted: float | None = None  # the one compared with alpha (Holm's, or p_value)
    tested: bool = True
    ci: tuple[float, float] | None = None
    paper_mean: float | None = None
    paper_std: float | None = None
    decimals: int = 3  # of mean, std and CI (online tables show step counts with 0)
    prefix: str = ""  # a bound the number is: "≥ " or "≤ " (a ratio of censored step counts)
    text: str | None = None  # shown instead of the number (e.g. "never": no ratio exists)


@dataclass
class Table:
    experiment: str
    run_id: str
    obs_dim: int
    metric: str
    paper_table: int | None
    methods: list[str]
    ns: list[int]
    cells: dict[tuple[str, int], Cell]
    optimal: dict[int, float] | None = None
    paper_optimal: float | None = None
    notes: list[str] = field(default_factory=list)
    summary: list[str] = field(default_factory=list)
    paper_std_shown: bool = False  # cells read (paper mean ± std) instead of (paper mean)
    ties: str = "first"  # the tie rule of the planned policies (value tables of a spec's key)
    correction: str = "none"  # of the bolding's p-values (significance.CORRECTIONS)
    samples: dict | None = None  # row -> its runs' values, a frame indexed by run, a column each

    @property
    def where(self) -> str:
        """What the rows are of: experiment, observations, and the run id and tie rule where
        they are not the default (the end of every caption)."""
        where = f"{self.experiment}, {self.obs_dim}-D observations"
        if self.run_id != "main":
            where += f", run id {self.run_id}"
        if self.ties != "first":
            where += f", ties: {self.ties}"
        return where

    @property
    def description(self) -> str:
        text = METRIC_TEXT[self.metric]
        return f"{text[0].upper()}{text[1:]} ({self.where})"

    @property
    def title(self) -> str:
        head = f"Table {self.paper_table}: " if self.paper_table else ""
        return head + self.description

    @property
    def label(self) -> str:
        return self.label_of(self.metric)

    def label_of(self, kind: str) -> str:
        """The LaTeX label of a table of ``kind`` (its metric, or 'online')."""
        ties = "" if self.ties == "first" else f"-ties-{self.ties}"
        return f"tab:orl-{self.experiment}-{self.run_id}-d{self.obs_dim}-{kind}{ties}"

    def column_label(self, col, latex: bool = False) -> str:
        """The header of column ``col`` (an N here; online tables have other columns)."""
        return f"$N = {col}$" if latex else fmt_n(col)


def fmt_n(n: int) -> str:
    return f"N = {n}"
