"""No benchmark results in the code's prose (issue 30, part 5).

A measured figure written into a comment, a docstring, a help text or a message drifts from
what the code does the day the code changes (``flexarm plan --help`` once said the network
answers "in about a millisecond" when it took 8 ms).  The prose keeps the reasoning and names
the benchmark or the page that measures it; the figures live in docs/ and report/.

This test reads every comment and string literal of ``flexarm_planner/`` and ``flexarm_sim/``
(with :mod:`tokenize`: comment blocks and implicitly concatenated strings are joined, so a
sentence broken over lines is read whole) and the comments of ``config/**/*.yaml``, and fails
on the shapes a benchmark result takes there: a time with a word of measuring ("about 25 ms",
"took 0.56 s", "median 2.87 ms", "0.2 ms per trajectory", "5 s on one core"), a speed-up ("2.5
times cheaper"), a share of plans or a suppression ("62.7 / 67.3 %", "9 % of the plans",
"within 7.4 % of RK4", "mean suppression 62.7 %"), a count of a run ("on 200 development
requests").  Settings, limits, physical constants and the equations' reference values are no
results and do not match ("RK4 at 2 ms", "default 4 ms", "stable below about 5 ms", "529
rad/s", "from rest at 0 in 1 s").
"""
from __future__ import annotations

import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("flexarm_planner", "flexarm_sim")

_NUM = r"\d[\d.,]*(?:e-?\d+)?"
_RANGE = rf"{_NUM}(?:\s*(?:-|to)\s*{_NUM})?"
_TIME = r"(?:ms|us|µs|s|sec|seconds|min|minutes)\b"

#: (name, pattern) of the shapes a measured figure takes in prose.
PATTERNS = [
    # "about 25 ms", "~0.2 ms", "about 0.4-0.6 s" (not a bound: "stable below about 5 ms",
    # "a stable RK4 step to about 5 ms")
    ("approximate time",
     re.compile(rf"(?<!below )(?<!to )(?:\babout|~)\s*{_RANGE}\s*{_TIME}", re.I)),
    # "in about a millisecond", "loading takes about a second"
    ("approximate time in words",
     re.compile(r"\b(?:about|roughly|nearly)\s+(?:a|one|half a)\s+"
                r"(?:microsecond|millisecond|second|minute)s?\b", re.I)),
    # "well under 1 ms" (a measured cost, not the bound it is compared with)
    ("time below a figure",
     re.compile(rf"\b(?:well|far)\s+(?:under|below)\s+{_NUM}\s*{_TIME}", re.I)),
    # "took 0.56-0.83 s", "costs about 0.2 ms", "takes 0.25-0.4 s"
    ("time taken",
     re.compile(rf"\b(?:took|takes|taking|costs?|lasted)\s+(?:about\s+|~\s*)?{_RANGE}\s*{_TIME}",
                re.I)),
    # "median 2.87 ms", "mean 7.13 s", "p99 3 ms"
    ("statistic of a time",
     re.compile(rf"\b(?:median|mean|p\d\d)\s+(?:of\s+)?{_RANGE}\s*{_TIME}", re.I)),
    # "0.2 ms per trajectory", "4 ms per plan", "~16 us per point", "1 ms more per plan"
    ("time per unit of work",
     re.compile(rf"{_NUM}\s*(?:ms|us|µs|s)\s+(?:more\s+)?(?:per|a|each)\s+"
                r"(?:plan|call|trajectory|point|request|kernel|line|search|sample)s?\b", re.I)),
    # "0.4-0.6 s on the 2-core development machine", "5 s on one core"
    ("time on a machine",
     re.compile(rf"{_RANGE}\s*{_TIME}\s+on\s+(?:the|this|a|one|our)\s+[\w -]{{0,30}}?"
                r"(?:machine|core|computer|cpu)\b", re.I)),
    # "2.5 times cheaper", "~10^5 times slower", "at 1.7 x the time of"
    ("speed-up",
     re.compile(rf"{_NUM}(?:\^\d+)?\s*(?:x|times)\s+(?:faster|slower|cheaper|dearer|quicker|"
                r"the (?:time|cost)|as (?:fast|slow|long|much))\b", re.I)),
    ("speed-up in words",
     re.compile(r"\b(?:twice as (?:much|fast|slow|long)|(?:about )?half the time|"
                r"a (?:third|quarter|fifth|tenth) of the (?:cost|time|cpu))\b", re.I)),
    # "62.7 / 67.3 %" (paper / coupled suppression of a run)
    ("pair of percentages", re.compile(rf"\d+\.\d\s*%?\s*/\s*\d+\.\d\s*%")),
    # "mean suppression 62.7 %", "share ... 93.2 %"
    ("suppression or share",
     re.compile(rf"\b(?:suppression|share)\b[^.;:()]{{0,40}}?-?{_NUM}\s*%", re.I)),
    # "within 7.4 % of RK4", "within 0.6 % of its 0.25 ms value"
    ("relative error of a run", re.compile(rf"\bwithin\s+{_NUM}\s*%\s+of\b", re.I)),
    # "runs 9 % of the plans again", "10 % of 200 general development requests"
    ("share of plans",
     re.compile(rf"{_NUM}\s*%\s+of\s+(?:the\s+)?(?:\d[\d,]*\s+)?(?:[\w-]+\s+){{0,2}}?"
                r"(?:plans|requests|goals|samples|answers)\b", re.I)),
    # "on 200 development requests", "of 24,000 plans of random requests"
    ("count of a run",
     re.compile(r"\b(?:on|of|over)\s+(?:the\s+)?\d[\d,]*\s+(?:general\s+|random\s+|paper-slice\s+)?"
                r"(?:development\s+|dev\s+)?(?:requests|plans|goals)\b(?!\s+per\b)", re.I)),
    ("count of development requests",
     re.compile(r"\b\d[\d,]*\s+(?:general\s+)?(?:development|dev)\s+(?:requests|goals|plans)\b",
                re.I)),
]

#: Figures still in the code, by (file, the matched text), each with the reason it cannot go
#: yet: none.
ALLOWED: set[tuple[str, str]] = set()


def _literal_text(token: str) -> str:
    """The text of a string literal token: prefix and quotes off, f-string fields removed."""
    m = re.match(r"(?is)([rbuf]*)('''|\"\"\"|'|\")(.*)\2\Z", token)
    if not m:
        return token
    text = m.group(3)
    if "f" in m.group(1).lower():
        text = re.sub(r"\{[^{}]*\}", " ", text)
    return text


def prose(source: str) -> list[tuple[int, str]]:
    """(first line, text) of every comment block and string literal of ``source``; a block is
    consecutive comment lines, or implicitly concatenated strings, joined with spaces."""
    out: list[tuple[int, str]] = []
    block: list[str] = []
    start = 0
    kind = None
    last_row = -1

    def flush() -> None:
        nonlocal block, kind
        if block:
            out.append((start, re.sub(r"\s+", " ", " ".join(block)).strip()))
        block, kind = [], None

    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            text = re.sub(r"^#+:?", "", tok.string)
            if kind != "comment" or tok.start[0] != last_row + 1:
                flush()
                kind, start = "comment", tok.start[0]
            block.append(text)
            last_row = tok.start[0]
        elif tok.type == tokenize.STRING:
            if kind != "string":
                flush()
                kind, start = "string", tok.start[0]
            block.append(_literal_text(tok.string))
            last_row = tok.end[0]
        elif tok.type in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT):
            if kind == "string" and tok.type == tokenize.NEWLINE:
                flush()
            continue
        else:
            flush()
    flush()
    return out


def yaml_comments(source: str) -> list[tuple[int, str]]:
    """(line, text) of the comments of a YAML file (a ``#`` outside quotes), a block per run of
    consecutive comment lines."""
    out: list[tuple[int, str]] = []
    for i, line in enumerate(source.splitlines(), 1):
        m = re.search(r"(?:^|\s)#(.*)$", line)
        text = m.group(1) if m else None
        if text is not None and out and out[-1][0] + out[-1][1].count("\n") == i - 1:
            out[-1] = (out[-1][0], out[-1][1] + "\n" + text)
        elif text is not None:
            out.append((i, text))
    return [(i, re.sub(r"\s+", " ", t).strip()) for i, t in out]


def figures(texts: list[tuple[int, str]]) -> list[tuple[int, str, str]]:
    """(line, pattern name, matched text) of every figure in ``texts``."""
    found = []
    for line, text in texts:
        for name, pattern in PATTERNS:
            for m in pattern.finditer(text):
                found.append((line, name, m.group(0)))
    return found


def _sources() -> list[Path]:
    files = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]
    assert files, "no sources found"
    return files


def _yaml_files() -> list[Path]:
    return sorted((ROOT / "config").rglob("*.yaml"))


@pytest.mark.parametrize("path", _sources() + _yaml_files(),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_measured_figure_in_the_prose(path: Path) -> None:
    rel = path.relative_to(ROOT).as_posix()
    source = path.read_text(encoding="utf-8")
    texts = yaml_comments(source) if path.suffix == ".yaml" else prose(source)
    bad = [f"{rel}:{line}: {name}: {text!r}" for line, name, text in figures(texts)
           if not any(rel == f and allowed in text for f, allowed in ALLOWED)]
    assert not bad, ("measured figures in comments, docstrings or messages (give the reasoning "
                     "and name the benchmark or doc that measures it; keep the figures in "
                     "docs/):\n" + "\n".join(bad))


def test_the_allow_list_is_still_needed() -> None:
    """Every allowed figure is still there: one that went is taken off :data:`ALLOWED`."""
    stale = []
    for rel, allowed in sorted(ALLOWED):
        texts = prose((ROOT / rel).read_text(encoding="utf-8"))
        if not any(allowed in text for _, _, text in figures(texts)):
            stale.append(f"{rel}: {allowed!r}")
    assert not stale, "allowed figures no longer found (remove them from ALLOWED): " + \
        ", ".join(stale)


@pytest.mark.parametrize("sentence", [
    "# heavy (about 0.5 s), and only the figures need it",
    '"""... about 0.4-0.6 s on the 2-core development machine), and every further one (about '
    '25 ms each)."""',
    "# A first plan in a fresh process took 0.56-0.83 s beyond the import",
    "#: QC on the coupled model, median 2.87 ms; 2 paper steps",
    '"with a note); about 0.8 ms per plan, a few ms for the ~10 % it catches"',
    '"log line costs ~0.2 ms of the node\'s CPU)"',
    '"(rclpy deserializes ~16 us per point on this machine)"',
    "#: (about 5 s on one core; more on a busy machine) runs to its end",
    '"""Taylor of degree 8; about 2.5 times cheaper than torch.linalg.matrix_exp"""',
    "#: 1 blended step at 30 ms: paper / coupled mean suppression 62.7 / 67.3 %, none worse",
    "#: three of up to 7 % (wrong at 1 ms too) and runs 9 % of the plans again.",
    "#: Chosen for the plans, not for J: at 10 ms J is within 7.4 % of RK4 at 0.2 ms",
    "#: (on 200 development requests it flagged 21 default plans)",
    "#: of 24,000 plans of random requests of the domain",
    '"BPNN / PSO suppression share on 40 development requests: 57.0 %"',
    '"(its steps alone, checked by the coupled guard; about half the time)"',
    '"planning method (bpnn: the network answers in about a millisecond)"',
    "# does not pay for it (loading takes about a second in a fresh process)",
    "#: result and QC, building the trajectory: well under 1 ms; docs/planning.md).",
])
def test_a_figure_put_back_is_found(sentence: str) -> None:
    assert figures(prose(sentence + "\n")), sentence


@pytest.mark.parametrize("sentence", [
    "#: RK4 step of the coupled check: 2 ms (the default, COUPLED_CHECK_STEP)",
    '"""coupled_dt: RK4 step of the coupled model\'s, s (> 0; stable below about 5 ms)."""',
    "#: model's stiff 529 rad/s mode bounds a stable RK4 step to about 5 ms, so the",
    '"""Every motion: from rest at 0 to rest at the goal in ``duration`` = 1 s."""',
    "#: a factor |R(i w h)|^2 = 0.983 per step, M_11(0) = 4412.5",
    '"""default 4 ms: its accuracy against 0.1 ms and its cost are in docs/planning.md"""',
    '"motion duration [s] (default 1.0); 0 = the fastest calm move"',
    '"robustness factors must be above -100 %"',
    '"""A suppression as a percentage with one decimal ("62.5 %"), "n/a" where undefined."""',
    'f"BPNN / PSO mean suppression: {100 * share:.1f} % (paper)"',
    'f"warm-up {took:.2f} s; {summary}"',
    "#: sqrt(2e-6) = 0.14 % of the joint displacement",
    "#: learning_rate: Adam's initial rate, cosine-annealed to 1 % of it over ``steps``.",
])
def test_a_setting_or_a_constant_is_not_a_figure(sentence: str) -> None:
    assert not figures(prose(sentence + "\n")), sentence
