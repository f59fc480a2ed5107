r"""The user-study toolkit: response validation, the paper's analysis, and the a-priori power analysis.

All statistics come from :mod:`scipy.stats` (Mann–Whitney U, Benjamini–Hochberg, bootstrap, the
noncentral t); nothing here re-implements a test. The one piece computed here is the BCa acceleration of
the bootstrap CI of a mean, from the jackknife in closed form (see :func:`bootstrap_ci`), so that a study
of 10⁶ answers analyses in memory linear in its size.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import warnings
from array import array
from pathlib import Path

import numpy as np
from scipy import special, stats

from legibot_jax.errors import InputError
from legibot_jax.evaluation._inputs import positive, probability
from legibot_jax.evaluation.legibility import EQ11_WEIGHTS
from legibot_jax.evaluation.plots import bar_with_ci, grouped_bars_with_ci
from legibot_jax.outputs import atomic_path, write_json

#: Required columns of responses.csv, in the documented order.
RESPONSE_COLUMNS = ("participant", "planner", "scenario", "arrangement", "partial", "answer")
#: Allowed answers: the true table, another table, or "not sure".
ANSWERS = ("target", "other", "unsure")
#: Asymptotic relative efficiency of the Wilcoxon–Mann–Whitney test to the t test for a normal parent.
ARE_NORMAL = 3.0 / math.pi
ALTERNATIVES = ("two-sided", "greater", "less")


@dataclasses.dataclass(frozen=True)
class Response:
    """One validated answer. ``row`` is the 1-based data row (line ``row + 1`` of the file)."""

    participant: str
    planner: str
    scenario: str
    arrangement: str
    partial: int
    answer: str
    row: int


# ---- reading ---------------------------------------------------------------------------------

#: The string columns of responses.csv; :class:`ResponseTable` stores them as integer codes.
LABEL_COLUMNS = ("participant", "planner", "scenario", "arrangement")
#: The planner labels whose test direction is implied: the first is the treatment.
DEFAULT_PLANNERS = ("legible", "baseline")
#: Most resampled values :func:`bootstrap_ci` holds at once (resamples are drawn in batches): about 32 MB.
BOOTSTRAP_BATCH_VALUES = 2_000_000
#: Most answer rows in a responses.csv (the study-size limit): 10⁶ rows analyse in about 150 MB more than the
#: imports and memory grows linearly, so 10⁷ stay under about 2 GB. A real study has 10³–10⁵ rows.
MAX_RESPONSE_ROWS = 10_000_000


@dataclasses.dataclass(frozen=True, eq=False)
class ResponseTable:
    """Validated answers stored by column: a few bytes per answer plus one string per distinct label.

    Attributes:
        codes: ``{column: int32 array}`` for each of :data:`LABEL_COLUMNS`; a value indexes ``labels[column]``.
        labels: ``{column: tuple of str}``, each in order of first appearance (``planner`` lower-cased).
        partial: ``int8`` array of 1, 2 or 3.
        answer: ``int8`` array of indices into :data:`ANSWERS`.
        row: ``int64`` array of the 1-based data rows.
        source: The file read.
    """

    codes: dict
    labels: dict
    partial: np.ndarray
    answer: np.ndarray
    row: np.ndarray
    source: str

    def __len__(self) -> int:
        return len(self.row)

    def responses(self) -> list[Response]:
        """The answers as :class:`Response` objects, in file order."""
        lab = self.labels
        cols = [self.codes[c].tolist() for c in LABEL_COLUMNS]
        return [Response(lab["participant"][p], lab["planner"][pl], lab["scenario"][s], lab["arrangement"][a], k,
                         ANSWERS[ans], r)
                for p, pl, s, a, k, ans, r in zip(*cols, self.partial.tolist(), self.answer.tolist(),
                                                  self.row.tolist())]

    @classmethod
    def from_responses(cls, responses, source: str = "") -> "ResponseTable":
        """A table of :class:`Response` objects (e.g. built in Python rather than read from a file)."""
        interned = {c: {} for c in LABEL_COLUMNS}
        codes = {c: [interned[c].setdefault(getattr(r, c), len(interned[c])) for r in responses]
                 for c in LABEL_COLUMNS}
        return cls({c: np.asarray(v, dtype=np.int32) for c, v in codes.items()},
                   {c: tuple(d) for c, d in interned.items()},
                   np.asarray([r.partial for r in responses], dtype=np.int8),
                   np.asarray([ANSWERS.index(r.answer) for r in responses], dtype=np.int8),
                   np.asarray([r.row for r in responses], dtype=np.int64), source)


def read_response_table(csv_path) -> ResponseTable:
    """Read and validate ``responses.csv`` into columns, streaming the file (one row per answer).

    Columns (extra columns are ignored; names are trimmed, values trimmed, ``planner`` and ``answer``
    lower-cased): ``participant`` (id), ``planner`` (e.g. legible / baseline), ``scenario``,
    ``arrangement`` (the goal arrangement / target shown), ``partial`` (1, 2 or 3 = the 0–25 %,
    25–50 %, 50–75 % cut), ``answer`` (``target``, ``other`` or ``unsure``). Memory is linear in the
    number of rows (about 30 bytes each) plus the distinct labels; the text is never held whole. At most
    :data:`MAX_RESPONSE_ROWS` rows are read.

    Raises:
        InputError: a missing file or column, an empty or malformed row, a bad value, a duplicate answer
            (naming the data row, 1-based, and the column), or more than :data:`MAX_RESPONSE_ROWS` rows; with
            ``source`` the file. Of several problems, the one on the earliest row is reported.
    """
    path = Path(csv_path)
    src = str(path)
    if not path.is_file():
        raise InputError("responses", "an existing CSV file", src)
    cols = {c: array("i") for c in LABEL_COLUMNS}
    partial, answer, rows = array("b"), array("b"), array("q")
    interned: dict[str, dict[str, int]] = {c: {} for c in LABEL_COLUMNS}
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            _parse_rows(f, src, cols, interned, partial, answer, rows)
    except InputError as e:
        # an earlier duplicate is the first problem in the file
        table = _table(cols, interned, partial, answer, rows, src)
        raise (_duplicate_error(table) or e) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError("responses", "a readable UTF-8 CSV file", str(e), source=src) from None
    except csv.Error as e:
        raise InputError("responses", "a well-formed CSV file", str(e), source=src) from None
    table = _table(cols, interned, partial, answer, rows, src)
    dup = _duplicate_error(table)
    if dup is not None:
        raise dup
    if not len(table):
        raise InputError("responses", "at least one answer row after the header", 0, source=src)
    return table


def _parse_rows(f, src, cols, interned, partial, answer, rows) -> None:
    """Validate the CSV rows of ``f`` and append them to the column arrays (raises on the first bad row)."""
    reader = csv.reader(f)
    header = next(reader, None)
    if header is None:
        raise InputError("header", f"a header row with the columns {', '.join(RESPONSE_COLUMNS)}", "an empty file",
                         source=src)
    header = [h.strip().lower() for h in header]
    missing = [c for c in RESPONSE_COLUMNS if c not in header]
    if missing:
        raise InputError("header", f"the columns {', '.join(RESPONSE_COLUMNS)} (missing: {', '.join(missing)})",
                         header, source=src)
    dup = sorted({h for h in header if header.count(h) > 1 and h in RESPONSE_COLUMNS})
    if dup:
        raise InputError("header", "each column once", dup, source=src)
    n_fields = len(header)
    label_idx = [(c, header.index(c), interned[c], cols[c]) for c in LABEL_COLUMNS]
    i_partial, i_answer = header.index("partial"), header.index("answer")
    _append_rows(reader, src, n_fields, label_idx, i_partial, i_answer, partial, answer, rows)


_PARTIAL_CODE = {"1": 1, "2": 2, "3": 3}
_ANSWER_CODE = {a: i for i, a in enumerate(ANSWERS)}


def _append_rows(reader, src, n_fields, label_idx, i_partial, i_answer, partial, answer, rows) -> None:
    """Append the data rows of ``reader`` to the column arrays: skip blank lines, raise on the first bad row."""

    def blank(fields) -> bool:
        return all(not x.strip() for x in fields)

    for r, fields in enumerate(reader, start=1):
        if len(rows) >= MAX_RESPONSE_ROWS:
            raise InputError("responses", f"at most {MAX_RESPONSE_ROWS:,} answer rows (the study-size limit)",
                             f"more, from row {r} on", source=src)
        if len(fields) != n_fields:
            if blank(fields):
                continue  # blank line
            raise InputError(f"row {r}", f"{n_fields} comma-separated fields (as in the header)", len(fields),
                             source=src)
        values = []
        for c, i, _, _ in label_idx:
            v = fields[i].strip()
            if not v:
                if blank(fields):
                    break
                raise InputError(f"row {r}, column {c!r}", "a non-empty value", v, source=src)
            values.append(v)
        else:
            k = _PARTIAL_CODE.get(fields[i_partial].strip())
            if k is None:
                raise InputError(f"row {r}, column 'partial'", "1, 2 or 3 (the 0–25 %, 25–50 %, 50–75 % cut)",
                                 fields[i_partial].strip(), source=src)
            a = _ANSWER_CODE.get(fields[i_answer].strip().lower())
            if a is None:
                raise InputError(f"row {r}, column 'answer'", "target, other or unsure", fields[i_answer].strip(),
                                 source=src)
            values[1] = values[1].lower()  # planner
            for (_, _, codes, col), v in zip(label_idx, values):
                code = codes.get(v)
                if code is None:
                    code = codes[v] = len(codes)
                col.append(code)
            partial.append(k)
            answer.append(a)
            rows.append(r)


def _table(cols, interned, partial, answer, rows, src) -> ResponseTable:
    """The parsed column arrays (``array.array``) and interned labels as a :class:`ResponseTable`."""
    return ResponseTable({c: np.array(cols[c], dtype=np.int32) for c in LABEL_COLUMNS},
                         {c: tuple(interned[c]) for c in LABEL_COLUMNS}, np.array(partial, dtype=np.int8),
                         np.array(answer, dtype=np.int8), np.array(rows, dtype=np.int64), src)


def _duplicate_error(t: ResponseTable) -> InputError | None:
    """The error for the earliest row that repeats an earlier (participant, planner, scenario, arrangement, partial)."""
    n = len(t)
    if n < 2:
        return None
    keys = [t.codes[c] for c in LABEL_COLUMNS] + [t.partial]
    order = np.lexsort([np.arange(n)] + keys[::-1])  # by key, then file order
    same = np.ones(n - 1, dtype=bool)
    for k in keys:
        ks = k[order]
        same &= ks[1:] == ks[:-1]
    if not same.any():
        return None
    pos = np.arange(n)
    first = np.maximum.accumulate(np.where(np.r_[True, ~same], pos, 0))  # start of each run of equal keys
    dup_pos = np.flatnonzero(same) + 1
    dup, orig = order[dup_pos], order[first[dup_pos]]
    j = int(np.argmin(dup))
    d, o = int(dup[j]), int(orig[j])
    key = [t.labels[c][t.codes[c][d]] for c in LABEL_COLUMNS] + [str(int(t.partial[d]))]
    return InputError(f"row {t.row[d]}", "one answer per participant, planner, scenario, arrangement and "
                      f"partial (the same as row {t.row[o]})", ", ".join(key), source=t.source)


def read_responses(csv_path) -> list[Response]:
    """Read and validate ``responses.csv`` as a list of :class:`Response` (see :func:`read_response_table`).

    Raises:
        InputError: as :func:`read_response_table`.
    """
    return read_response_table(csv_path).responses()


# ---- statistics --------------------------------------------------------------------------------

def bootstrap_ci(values, *, n_resamples: int = 1000, confidence: float = 0.95, seed: int = 0):
    r"""Bootstrap CI of the mean, BCa, seeded: the interval of :func:`scipy.stats.bootstrap` in bounded memory.

    The bootstrap distribution is :func:`scipy.stats.bootstrap`'s own (the same seeded draws, taken in
    batches of at most :data:`BOOTSTRAP_BATCH_VALUES` resampled values). The BCa correction is scipy's
    (Efron & Tibshirani 14.3, 15.4) with the jackknife of the mean in closed form: leaving out
    :math:`x_i` moves the mean by :math:`(\bar x - x_i)/(n-1)`, so scipy's
    :math:`U_i = (n-1)(\bar\theta_{(\cdot)} - \theta_{(i)}) = x_i - \bar x` and

    .. math:: \hat a = \frac{1}{6}\,\frac{\sum_i U_i^3 / n^3}{\big(\sum_i U_i^2 / n^2\big)^{3/2}},

    which needs O(n) memory where scipy's jackknife builds an n × (n − 1) table. The result equals
    ``scipy.stats.bootstrap(..., method="BCa")`` to rounding. Falls back to the percentile interval of the
    same draws where BCa is undefined. Constant data give ``(v, v)`` (every resample has that mean);
    fewer than two values give ``(None, None)``.

    Returns:
        ``(low, high)`` floats or ``None``.
    """
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    n = len(x)
    if n < 2:
        return None, None
    if np.ptp(x) == 0:
        return float(x[0]), float(x[0])
    batch = max(1, min(n_resamples, BOOTSTRAP_BATCH_VALUES // n))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kw = dict(n_resamples=n_resamples, confidence_level=confidence, method="percentile", batch=batch)
        try:
            res = stats.bootstrap((x,), np.mean, rng=np.random.default_rng(seed), **kw)
        except TypeError:  # scipy < 1.15
            res = stats.bootstrap((x,), np.mean, random_state=np.random.default_rng(seed), **kw)
        theta_b = np.asarray(res.bootstrap_distribution, dtype=np.float64)
        theta = np.mean(x)
        pct = (np.count_nonzero(theta_b < theta) + np.count_nonzero(theta_b <= theta)) / (2 * len(theta_b))
        z0 = special.ndtri(pct)
        u = x - theta
        a_hat = 1 / 6 * (np.sum(u ** 3) / n ** 3) / (np.sum(u ** 2) / n ** 2) ** 1.5
        z_alpha = float(special.ndtri((1 - confidence) / 2))
        levels = []
        for z in (z_alpha, -z_alpha):
            num = z0 + z
            levels.append(special.ndtr(z0 + num / (1 - a_hat * num)))
        levels = np.asarray(levels, dtype=np.float64)
        if np.all(np.isfinite(levels)):
            quantile = getattr(stats, "quantile", None)  # scipy ≥ 1.15; the same "linear" rule as np.quantile
            lo, hi = (quantile(theta_b, levels) if quantile is not None
                      else np.quantile(theta_b, levels, method="linear"))
            if np.isfinite(lo) and np.isfinite(hi):
                return float(lo), float(hi)
    lo, hi = res.confidence_interval  # the percentile interval of the same draws
    if np.isfinite(lo) and np.isfinite(hi):
        return float(lo), float(hi)
    return None, None


def benjamini_hochberg(p_values) -> np.ndarray:
    """Benjamini–Hochberg adjusted p-values (:func:`scipy.stats.false_discovery_control`, ``method='bh'``).

    NaN entries (an undefined test) stay NaN and do not count towards the number of tests.
    """
    p = np.asarray(p_values, dtype=np.float64).reshape(-1)
    out = np.full_like(p, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        out[ok] = stats.false_discovery_control(p[ok], method="bh")
    return out


def mann_whitney(a, b, alternative: str = "two-sided") -> dict:
    r"""Mann–Whitney U test of ``a`` against ``b`` (:func:`scipy.stats.mannwhitneyu`, ``method='auto'``).

    Returns:
        ``U`` (the statistic of ``a``), ``p``, ``n_a``, ``n_b``, the common-language effect size
        :math:`U / (n_a n_b)` (P(a > b) + ½P(a = b)) and the rank-biserial correlation :math:`2U/(n_a n_b) - 1`.
        ``p`` is ``None`` where the test is undefined (e.g. every value tied).
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = stats.mannwhitneyu(a, b, alternative=alternative, method="auto")
    u, p = float(res.statistic), float(res.pvalue)
    cles = u / (len(a) * len(b))
    return {"U": u, "p": p if math.isfinite(p) else None, "alternative": alternative, "n_a": len(a), "n_b": len(b),
            "cles": cles, "rank_biserial": 2 * cles - 1}


def _stars(p) -> str:
    if p is None or not math.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "n.s."


# ---- analysis ------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class UnitScores:
    """Per (participant, planner) unit, in order of first appearance in the file: codes and scores.

    Attributes:
        participant: Participant code per unit (into ``labels["participant"]`` of the table).
        planner: Planner code per unit.
        n_trials: Distinct (scenario, arrangement) pairs answered.
        correct: ``(units, 3)`` share of ``target`` answers per partial.
        unsure: ``(units, 3)`` share of ``unsure`` answers per partial.
        L: Eq. 11 of ``correct``.
    """

    participant: np.ndarray
    planner: np.ndarray
    n_trials: np.ndarray
    correct: np.ndarray
    unsure: np.ndarray
    L: np.ndarray


def unit_scores(table: ResponseTable) -> UnitScores:
    r"""Per participant and planner: trials, correctness and "unsure" rates per partial, and L (Eq. 11).

    Vectorised group-bys (``np.unique``, ``np.bincount``, ``np.lexsort``): time O(n log n), memory O(n).
    ``correct_k`` is the share of that participant's partial-k answers that name the target;
    :math:`L = \sum_k \mathrm{correct}_k / k \,/ \sum_k 1/k` (:func:`~legibot_jax.evaluation.legibility.eq11_score`).

    Raises:
        InputError: a participant without an answer for some partial under a planner (the first such
            participant in the file).
    """
    n_pl = max(1, len(table.labels["planner"]))
    key = table.codes["participant"].astype(np.int64) * n_pl + table.codes["planner"]
    uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
    by_first = np.argsort(first, kind="stable")
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[by_first] = np.arange(len(uniq))
    unit = rank[inv.reshape(-1)]  # unit ids in order of first appearance
    n_u = len(uniq)
    ukey = uniq[by_first]
    slot = unit * 3 + (table.partial.astype(np.int64) - 1)
    count = np.bincount(slot, minlength=3 * n_u).reshape(n_u, 3)
    if np.any(count == 0):
        u = int(np.flatnonzero(np.any(count == 0, axis=1))[0])
        k = int(np.flatnonzero(count[u] == 0)[0]) + 1
        pid = table.labels["participant"][int(ukey[u] // n_pl)]
        planner = table.labels["planner"][int(ukey[u] % n_pl)]
        rows = table.row[np.flatnonzero(unit == u)[:5]]
        raise InputError(f"participant {pid!r}", f"answers for partials 1, 2 and 3 under planner {planner!r}",
                         f"none for partial {k} (rows {', '.join(str(r) for r in rows)}…)", source=table.source)
    target = np.bincount(slot, weights=table.answer == ANSWERS.index("target"), minlength=3 * n_u).reshape(n_u, 3)
    unsure = np.bincount(slot, weights=table.answer == ANSWERS.index("unsure"), minlength=3 * n_u).reshape(n_u, 3)
    pair = table.codes["scenario"].astype(np.int64) * max(1, len(table.labels["arrangement"])) \
        + table.codes["arrangement"]
    o = np.lexsort((pair, unit))
    us, ps = unit[o], pair[o]
    new = np.r_[True, (us[1:] != us[:-1]) | (ps[1:] != ps[:-1])]
    n_trials = np.bincount(us[new], minlength=n_u)
    correct = target / count
    w = EQ11_WEIGHTS
    L = (correct[:, 0] * w[0] + correct[:, 1] * w[1] + correct[:, 2] * w[2]) / w.sum()  # eq11_score, per unit
    return UnitScores(ukey // n_pl, ukey % n_pl, n_trials, correct, unsure / count, L)


def participant_scores(responses) -> list[dict]:
    """:func:`unit_scores` as one dict per participant and planner (the columns of ``participants.csv``).

    Args:
        responses: A :class:`ResponseTable` or a list of :class:`Response`.

    Raises:
        InputError: a participant without an answer for some partial under a planner.
    """
    table = responses if isinstance(responses, ResponseTable) else ResponseTable.from_responses(responses)
    s = unit_scores(table)
    return [_unit_row(table, s, u) for u in range(len(s.L))]


def _unit_row(table: ResponseTable, s: UnitScores, u: int) -> dict:
    row = {"participant": table.labels["participant"][int(s.participant[u])],
           "planner": table.labels["planner"][int(s.planner[u])], "n_trials": int(s.n_trials[u])}
    for k in (1, 2, 3):
        row[f"correct_{k}"] = float(s.correct[u, k - 1])
        row[f"unsure_{k}"] = float(s.unsure[u, k - 1])
    row["L"] = float(s.L[u])
    return row


def planner_order(names) -> list[str]:
    """Planners in report order: legible, baseline first, the rest sorted."""
    names = set(names)
    first = [n for n in DEFAULT_PLANNERS if n in names]
    return first + sorted(names - set(first))


def tested_groups(planners, treatment: str | None = None, source: str | None = None) -> tuple[str, str]:
    """``(treatment, control)`` of the two planner labels: which group is tested against which.

    With the labels legible and baseline the treatment defaults to legible; with any other labels it must
    be named, since nothing else says which way a one-tailed test points.

    Raises:
        InputError: ``treatment`` missing for other labels, or not one of the two labels.
    """
    planners = list(planners)
    if treatment is None:
        if set(planners) == set(DEFAULT_PLANNERS):
            return DEFAULT_PLANNERS
        raise InputError("treatment", f"--treatment naming the tested group, {planners[0]!r} or {planners[1]!r} "
                         "(only for legible vs baseline is the direction of the test implied)", None, source=source)
    t = treatment.strip().lower() if isinstance(treatment, str) else None
    if t not in planners:
        raise InputError("treatment", f"one of the file's planners, {planners[0]!r} or {planners[1]!r}", treatment,
                         source=source)
    return t, next(p for p in planners if p != t)


_H1 = {"greater": ">", "less": "<", "two-sided": "≠"}


def analyze_responses(csv_path, out_dir, *, treatment: str | None = None, alternative: str = "greater",
                      alpha: float = 0.05, seed: int = 0, n_resamples: int = 1000, plots: bool = True) -> dict:
    r"""Analyse a study's responses as in the paper (Section IV), and write the results.

    For each participant and planner: the correctness rate per partial and L (Eq. 11). Between the two
    planners, the treatment against the control: a Mann–Whitney U test of L, one Mann–Whitney U test of
    the correctness rate per partial with Benjamini–Hochberg correction over the three partials, and
    seeded bootstrap 95 % CIs (``n_resamples``) of the mean L and mean correctness per planner.

    Memory and time are linear in the file's size (up to a sort): the file is parsed as a stream into
    columns, the scores are numpy group-bys and the bootstrap works in batches (see :func:`bootstrap_ci`).

    Files written to ``out_dir`` (each atomically, after all input was validated and analysed):
    ``participants.csv``, ``summary.json``, ``legibility.png`` (mean L with CIs, cf. Fig. 9) and
    ``partials.png`` (correctness per partial with CIs and BH-corrected significance, cf. Fig. 10).

    Args:
        csv_path: responses.csv.
        out_dir: Output folder (created).
        treatment: The planner label tested against the other one; required unless the labels are
            ``legible`` and ``baseline`` (then ``legible``). Case-insensitive.
        alternative: ``"greater"`` (H1: the treatment scores higher; the paper's one-tailed
            hypothesis), ``"two-sided"`` or ``"less"``.
        alpha: Significance level for the ``significant`` flags.
        seed: Seed of the bootstrap.
        n_resamples: Bootstrap resamples.
        plots: Write the two figures.

    Returns:
        The summary (the contents of ``summary.json``).

    Raises:
        InputError: bad responses (see :func:`read_response_table`), not exactly two planners, a missing
            or unknown ``treatment``, or bad options.
    """
    if alternative not in ALTERNATIVES:
        raise InputError("alternative", " or ".join(ALTERNATIVES), alternative)
    alpha = probability(alpha, "alpha")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int) or n_resamples < 10:
        raise InputError("n_resamples", "an integer ≥ 10", n_resamples)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("seed", "a non-negative integer", seed)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("out", "a folder", str(out))
    table = read_response_table(csv_path)
    present = planner_order(table.labels["planner"])
    if len(present) != 2:
        raise InputError("planner", "exactly two planners in the responses (e.g. legible and baseline)", present,
                         source=str(csv_path))
    a, b = planners = list(tested_groups(present, treatment, str(csv_path)))
    scores = unit_scores(table)
    code = {p: table.labels["planner"].index(p) for p in planners}
    sel = {p: np.flatnonzero(scores.planner == code[p]) for p in planners}
    plab = table.labels["participant"]
    shared = sorted(plab[c] for c in np.intersect1d(scores.participant[sel[a]], scores.participant[sel[b]]).tolist())
    boot = dict(n_resamples=n_resamples, seed=seed)

    per_planner = {}
    for p in planners:
        L = scores.L[sel[p]]
        lo, hi = bootstrap_ci(L, **boot)
        part = []
        for k in (1, 2, 3):
            c = scores.correct[sel[p], k - 1]
            clo, chi = bootstrap_ci(c, **boot)
            part.append({"partial": k, "mean": float(c.mean()), "ci95": [clo, chi],
                         "unsure": float(np.mean(scores.unsure[sel[p], k - 1]))})
        per_planner[p] = {"n_participants": len(L), "L_mean": float(L.mean()), "L_median": float(np.median(L)),
                          "L_sd": float(L.std(ddof=1)) if len(L) > 1 else None, "L_ci95": [lo, hi],
                          "partials": part}

    mw = mann_whitney(scores.L[sel[a]], scores.L[sel[b]], alternative)
    tests = [mann_whitney(scores.correct[sel[a], k - 1], scores.correct[sel[b], k - 1], alternative)
             for k in (1, 2, 3)]
    adjusted = benjamini_hochberg([np.nan if t["p"] is None else t["p"] for t in tests])
    for k, (t, q) in enumerate(zip(tests, adjusted), start=1):
        t["partial"] = k
        t["p_bh"] = float(q) if np.isfinite(q) else None
        t["significant"] = bool(t["p_bh"] is not None and t["p_bh"] < alpha)
    mw["significant"] = bool(mw["p"] is not None and mw["p"] < alpha)

    summary = {
        "responses": str(csv_path),
        "n_answers": len(table),
        "planners": planners,
        "treatment": a,
        "control": b,
        "comparison": f"{a} vs {b}",
        "hypothesis": f"H1: {a} {_H1[alternative]} {b} ({alternative})",
        "design": "between-subjects" if not shared else "within-subjects or mixed (MWU assumes independent groups)",
        "participants_in_both": shared,
        "alpha": alpha,
        "bootstrap": {"method": "BCa (percentile fallback)", "n_resamples": n_resamples, "seed": seed,
                      "confidence": 0.95},
        "per_planner": per_planner,
        "mann_whitney_L": mw,
        "per_partial_tests": tests,
        "files": ["participants.csv", "summary.json"] + (["legibility.png", "partials.png"] if plots else []),
    }

    # ---- write (all computed; each file atomic) ----
    if out.exists() and not out.is_dir():
        raise InputError("out", "a folder", str(out))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["participant", "planner", "n_trials", "correct_1", "correct_2", "correct_3",
                "unsure_1", "unsure_2", "unsure_3", "L"])
    for p in planners:
        idx = sel[p].tolist()
        pid = scores.participant[sel[p]].tolist()
        n_trials = scores.n_trials[sel[p]].tolist()
        vals = np.c_[scores.correct[sel[p]], scores.unsure[sel[p]], scores.L[sel[p]]].tolist()
        for j in sorted(range(len(idx)), key=lambda j: plab[pid[j]]):
            w.writerow([plab[pid[j]], p, n_trials[j], *(f"{v:.6g}" for v in vals[j])])
    with atomic_path(out / "participants.csv") as tmp:
        tmp.write_text(buf.getvalue(), encoding="utf-8")
    del buf
    if plots:
        bar_with_ci(out / "legibility.png", planners, [per_planner[p]["L_mean"] for p in planners],
                    [per_planner[p]["L_ci95"][0] for p in planners], [per_planner[p]["L_ci95"][1] for p in planners],
                    ylabel="legibility score L (Eq. 11)", points=[scores.L[sel[p]] for p in planners],
                    title=f"L (Eq. 11), MWU p = {_fmt_p(mw['p'])}, {alternative}")
        grouped_bars_with_ci(
            out / "partials.png", ["0–25 %", "25–50 %", "50–75 %"], planners,
            [[c["mean"] for c in per_planner[p]["partials"]] for p in planners],
            [[c["ci95"][0] for c in per_planner[p]["partials"]] for p in planners],
            [[c["ci95"][1] for c in per_planner[p]["partials"]] for p in planners],
            ylabel="correct answers (rate)", title="Correctness per partial (BH-corrected MWU)",
            stars=[_stars(t["p_bh"]) for t in tests])
    write_json(out / "summary.json", summary)
    return summary


def _fmt_p(p) -> str:
    return "n/a" if p is None else f"{p:.3g}"


# ---- power -------------------------------------------------------------------------------------------

def _t_power(n_per_group: float, d: float, alpha: float, tails: int, k: float) -> float:
    """Power of the two-sample t test run on ``k·n`` subjects per group (noncentral t)."""
    df = 2.0 * n_per_group * k - 2.0
    if df <= 0:
        return 0.0
    ncp = d * math.sqrt(n_per_group * k / 2.0)
    crit = stats.t.ppf(1.0 - alpha / tails, df)
    p = float(stats.nct.sf(crit, df, ncp))
    if tails == 2:
        p += float(np.nan_to_num(stats.nct.cdf(-crit, df, ncp)))
    return p


def power_wmw_details(effect_size: float, alpha: float = 0.05, power: float = 0.8, tails: int = 1) -> dict:
    r"""A-priori sample size of the Wilcoxon–Mann–Whitney test, G*Power's A.R.E. method, normal parent.

    G*Power approximates the WMW test by the two-sample t test on an *effective* sample of
    :math:`k = \mathrm{ARE} = 3/\pi` times as many subjects (the asymptotic relative efficiency of the
    WMW test to the t test when the parent distribution is normal). With :math:`n` subjects per group
    (equal allocation) the power is that of the noncentral t:

    .. math::

        \delta = d\,\sqrt{\frac{k\, n\, n}{n + n}}, \qquad \nu = 2kn - 2, \qquad
        1 - \beta = P\big(T_{\nu,\delta} > t_{\nu,\,1-\alpha/\text{tails}}\big)
        \;\big[+\, P(T_{\nu,\delta} < -t_{\nu,\,1-\alpha/2}) \text{ two-tailed}\big]

    and :math:`n` is the smallest integer reaching the asked power. This equals the (real-valued)
    t-test sample size divided by the ARE, rounded up per group. For d = 0.5, α = 0.05, power 0.8,
    one tail: n = 53 per group, N = 106 (the paper's 106 participants; the t test alone needs 51 + 51).

    Args:
        effect_size: Cohen's d (> 0).
        alpha: Type-I error rate in (0, 1).
        power: Wanted power 1 − β in (alpha, 1).
        tails: 1 or 2.

    Returns:
        ``n_per_group``, ``total``, ``actual_power``, ``are``, ``t_test_n_per_group`` and the inputs.

    Raises:
        InputError: an input out of range.
    """
    d = positive(effect_size, "effect_size")
    alpha = probability(alpha, "alpha")
    power = probability(power, "power")
    if isinstance(tails, bool) or tails not in (1, 2):
        raise InputError("tails", "1 or 2", tails)
    if power <= alpha / tails:
        raise InputError("power", f"a power greater than alpha/tails = {alpha / tails:g}", power)

    def smallest(k: float) -> int:
        lo, hi = 2, 4
        while _t_power(hi, d, alpha, tails, k) < power:
            lo, hi = hi, hi * 2
            if hi > 10**9:
                raise InputError("effect_size", "an effect size that needs fewer than 10⁹ subjects", d)
        while lo < hi:  # power is increasing in n: bisect for the first n that reaches it
            mid = (lo + hi) // 2
            if _t_power(mid, d, alpha, tails, k) >= power:
                hi = mid
            else:
                lo = mid + 1
        return lo

    n = smallest(ARE_NORMAL)
    return {"test": "Wilcoxon-Mann-Whitney (two groups), A.R.E. method, normal parent",
            "effect_size": d, "alpha": alpha, "power": power, "tails": tails, "are": ARE_NORMAL,
            "n_per_group": n, "total": 2 * n, "actual_power": _t_power(n, d, alpha, tails, ARE_NORMAL),
            "t_test_n_per_group": smallest(1.0)}


def power_wmw(effect_size: float, alpha: float = 0.05, power: float = 0.8, tails: int = 1) -> int:
    """Total sample size (both groups) of :func:`power_wmw_details`: 106 for d = 0.5, α = 0.05, power 0.8."""
    return int(power_wmw_details(effect_size, alpha, power, tails)["total"])
