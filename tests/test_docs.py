"""The documentation: README.md is the front page and links every docs/*.md page; every link
resolves; every repository path and module the pages name exists in the repository.

Checked statically (no import of the rig): a stale path in the docs is a failure listing each
one with its page and line, so a module moved in ``hil/`` shows at once where the docs still
point at the old place.

What counts as a repository path: an inline code span (outside fenced code blocks) that starts
with one of the repository's top-level folders (``hil/``, ``plant/``, ``controllers/``,
``dbc/``, ``tests/``, ``docs/``, ``examples/``) or is one of its top-level files
(``pyproject.toml``, ``rig``, ``README.md``, ``.ci/run``), optionally after ``./``, and that
looks like a file or a folder: its last part has an extension (``hil/nodes/launcher.py``), or it
ends in ``/`` (``hil/config/scenarios/``: folders are named with their slash). So a rerun entity
path such as ``plant/phase`` or ``plant/state/x_m`` is not one. Spans with a space, ``*``,
``<`` or ``{`` are patterns or commands, not paths, and are skipped, as are run-output paths
(``runs/...``, ``DIR/...``, ``X/...``). A pytest node id (``tests/test_x.py::test_y``) is
checked as its file.

Modules: every ``python -m NAME`` in a page (code blocks included) whose NAME is one of the
repository's packages must map to a module file; and a dotted name in a code span that starts
with a package (``hil.config.scenario.BOUNDS``, ``hil.bus.dbc.shipped(...)``) must name a module,
or a module and something that module defines (a def, a class, an assignment or an import).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tests.conftest import REPO as ROOT
from tests.conftest import hil
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [README, *DOCS]
README_MAX_LINES = 220

TOP_DIRS = ("hil", "plant", "controllers", "dbc", "tests", "docs", "examples")
TOP_FILES = ("pyproject.toml", "rig", "README.md", ".ci/run")
PACKAGES = ("hil", "plant", "controllers", "dbc", "tests")
RUN_OUTPUT = ("runs/", "DIR/", "X/", "OUT/")

FENCE = re.compile(r"^\s*(```|~~~)")
SPAN = re.compile(r"`([^`]+)`")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
PATH = re.compile(rf"^(?:(?:{'|'.join(TOP_DIRS)})/[\w.+/-]*|{'|'.join(re.escape(f) for f in TOP_FILES)})$")
PYTHON_M = re.compile(r"\bpython3?\s+-m\s+([A-Za-z_][\w.]*)")
DOTTED = re.compile(rf"^(?:{'|'.join(PACKAGES)})(?:\.[A-Za-z_]\w*)+$")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def rel(page: Path) -> str:
    return str(page.relative_to(ROOT))


def prose(page: Path) -> str:
    """The page with its fenced code blocks blanked (line numbers kept)."""
    out, fenced = [], False
    for line in page.read_text().splitlines():
        if FENCE.match(line):
            fenced = not fenced
            out.append("")
        else:
            out.append("" if fenced else line)
    return "\n".join(out)


def line_of(text: str, offset: int) -> int:
    return text.count("\n", 0, offset) + 1


def spans(page: Path):
    """(line, span text) of every inline code span outside fenced blocks; a span may wrap
    lines (its whitespace is then kept, so it counts as containing a space)."""
    text = prose(page)
    for m in SPAN.finditer(text):
        yield line_of(text, m.start()), m.group(1)


def links(page: Path):
    """(line, target) of every markdown link and image outside fenced blocks and code spans."""
    text = SPAN.sub(lambda m: " " * len(m.group(0)) if "\n" not in m.group(0) else m.group(0).replace("`", " "), prose(page))
    for m in LINK.finditer(text):
        yield line_of(text, m.start()), m.group(1)


def external(target: str) -> bool:
    return bool(re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I))  # http:, https:, mailto:


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: markup dropped, lower case, punctuation removed but
    hyphens and underscores, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link: its text
    text = text.replace("`", "").lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in prose(page).splitlines():
        m = HEADING.match(line)
        if not m:
            continue
        s = slug(m.group(2))
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f"{s}-{n}")
    return out


def module_file(dotted: str) -> Path | None:
    """The file a dotted module name maps to in the repository, or None."""
    base = ROOT.joinpath(*dotted.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def runnable(dotted: str) -> bool:
    """``python -m dotted`` finds something to run: a module, or a package with __main__."""
    base = ROOT.joinpath(*dotted.split("."))
    return base.with_suffix(".py").is_file() or (base / "__main__.py").is_file()


def defines(module: Path, name: str) -> bool:
    src = module.read_text()
    n = re.escape(name)
    pattern = rf"^\s*(?:async\s+)?(?:def|class)\s+{n}\b|^{n}\s*[:=]|^\s*(?:from\s+\S+\s+)?import\s+[^\n]*\b{n}\b"
    return re.search(pattern, src, re.M) is not None


def stale_dotted(name: str) -> str | None:
    """Why a dotted name does not resolve, or None if it does."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        mod = module_file(".".join(parts[:i]))
        if mod is None:
            continue
        if i == len(parts):
            return None
        if defines(mod, parts[i]):
            return None
        return f"{rel(mod)} defines no {parts[i]!r}"
    return "no such module"


def repo_path(span: str) -> str | None:
    """The repository path a code span names (pytest node id cut to its file), or None."""
    s = span.removeprefix("./")
    if any(c in s for c in " \t\n*<{") or s.startswith(RUN_OUTPUT):
        return None
    s = s.split("::", 1)[0]
    if not PATH.match(s):
        return None
    if s in TOP_FILES or s.endswith("/") or "." in s.rsplit("/", 1)[-1]:
        return s
    return None  # no extension, no slash: not a file path (a rerun entity path, plant/phase)


def fail_with(problems: list[str], what: str) -> None:
    if problems:
        pytest.fail(f"{len(problems)} {what}:\n  " + "\n  ".join(problems), pytrace=False)


def test_there_are_docs_pages():
    assert DOCS, "docs/ holds no *.md page"


def test_every_docs_page_is_linked_from_the_readme():
    linked = set()
    for _, target in links(README):
        if not external(target):
            linked.add((README.parent / target.split("#", 1)[0]).resolve())
    missing = [rel(p) for p in DOCS if p.resolve() not in linked]
    fail_with(missing, "docs page(s) not linked from README.md")


def test_every_relative_link_resolves():
    problems = []
    for page in PAGES:
        for line, target in links(page):
            if external(target):
                continue
            path_part, _, fragment = target.partition("#")
            dest = (page.parent / path_part).resolve() if path_part else page
            where = f"{rel(page)}:{line}: ({target})"
            if not dest.exists():
                problems.append(f"{where} -> {path_part}: no such file")
            elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
                problems.append(f"{where}: no heading #{fragment} in {dest.relative_to(ROOT)}")
    fail_with(problems, "broken link(s)")


def test_every_repository_path_in_the_docs_exists():
    problems = []
    for page in PAGES:
        for line, span in spans(page):
            path = repo_path(span)
            if path is not None and not (ROOT / path).exists():
                problems.append(f"{rel(page)}:{line}: `{span}` -> {path}: no such file or folder")
    fail_with(problems, "stale repository path(s) in the docs")


def test_every_module_run_with_python_m_exists():
    problems = []
    for page in PAGES:
        text = page.read_text()
        for m in PYTHON_M.finditer(text):
            name = m.group(1).rstrip(".")
            if name.split(".")[0] in PACKAGES and not runnable(name):
                problems.append(f"{rel(page)}:{line_of(text, m.start())}: python -m {name}: no module file")
    fail_with(problems, "stale module(s) run with python -m")


def test_every_dotted_name_in_the_docs_resolves():
    problems = []
    for page in PAGES:
        for line, span in spans(page):
            name = span.split("(", 1)[0]  # a call: hil.bus.dbc.shipped("...")
            if any(c.isspace() for c in span) or not DOTTED.match(name):
                continue
            why = stale_dotted(name)
            if why:
                problems.append(f"{rel(page)}:{line}: `{span}`: {why}")
    fail_with(problems, "stale dotted name(s) in the docs")


def test_readme_is_a_front_page():
    n = len(README.read_text().splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines; at most {README_MAX_LINES} (the rest belongs in docs/)"
    head = README.read_text().splitlines()[:6]
    assert "./rig main" in "\n".join(head) and "./rig test" in "\n".join(head), "README.md must open with ./rig main and ./rig test"


@pytest.mark.parametrize("page", DOCS, ids=rel)
def test_each_docs_page_has_a_title_and_links_back(page):
    lines = page.read_text().splitlines()
    assert lines and lines[0].startswith("# "), f"{rel(page)}: the first line is not a title"
    back = [t for _, t in links(page) if (page.parent / t.split("#", 1)[0]).resolve() == README.resolve()]
    assert back, f"{rel(page)}: no link back to README.md"


# ---------------------------------------------------------------------------------------------
# The checker itself, on small inputs


def test_repo_path_recognises_paths_and_skips_the_rest():
    assert repo_path("hil/nodes/launcher.py") == "hil/nodes/launcher.py"
    assert repo_path("./rig") == "rig"
    assert repo_path("hil/config/scenarios/") == "hil/config/scenarios/"
    assert repo_path("tests/bus/test_check.py::test_x") == "tests/bus/test_check.py"
    for not_a_path in ("plant/phase", "plant/state/{x_m,y_m}", "plant/inputs/*", "runs/main/", "DIR/cases/<id>.json",
                       "hil run --out DIR", "controller/plan/line_y_m", "bench/supplier.toml", "recording.rrd"):  # fmt: skip
        assert repo_path(not_a_path) is None, not_a_path


def test_stale_dotted_names_are_told_apart():
    assert stale_dotted("hil.bus.codec") is None
    assert stale_dotted("hil.bus.codec.RigCodec") is None
    assert stale_dotted("hil.bus.codec.NoSuchThing") is not None
    assert stale_dotted("hil.no_such_package.module") is not None


def test_slugs_follow_github():
    assert slug("`hil check`") == "hil-check"
    assert slug("The brakes: the study's, and the rig's that deliver Mt*") == "the-brakes-the-studys-and-the-rigs-that-deliver-mt"
    assert slug("Campaigns (`hil sweep`)") == "campaigns-hil-sweep"


# ---------------------------------------------------------------------------------------------
# hil results: the results page assembled from the runs' artefacts (tiny fake inputs here; the
# real ones come from hil compare, hil sweep envelope and hil bench --json)

COMPARE_MD = """# paper 0.9/0.3

| controller | left runway | max abs y [m] |
|---|---|---|
| none | True | 24.0 |
| mpc | False | 0.020 |
"""

SUMMARY_MD = """# Campaign envelope

Base `paper-0.9-0.3`; 33 envelope points (33 grid points x 1 samples), 2 controllers, 66 cases.

## Ranking: share of the envelope on which the runway is kept

| rank | controller | kept | left the runway | errors | worst max abs y [m] |
|---|---|---|---|---|---|
| 1 | mpc | 88.6% (936/1056) | 120 | 0 | 24.07 |
"""

BENCH = {
    "scenario": "paper 0.9/0.3", "repeat": 5, "started": "2026-12-16 16:40:00 +0000",
    "host": {"cpus": 2, "python": "3.11.2", "machine": "x86_64"},
    "controllers": {"mpc": {
        "realtime_factor_median": 53.2, "realtime_factor_min": 35.1, "realtime_factor_max": 56.0, "vs_jsbsim": 0.0395,
        "realtime_factor_recorded_median": 47.0, "recording_loop_cost_pct": 3.4, "recording_cost_pct": 13.0,
        "recording_file_ms_median": 46.6, "plant_us_per_physics_step_median": 0.57,
        "controller_solve_p50_us_median": 162.0, "controller_solve_p99_us_median": 277.0}},
    "jsbsim": {"version": "1.3.3", "model": "737", "dt_s": 1 / 120, "realtime_factor_median": 1347.0,
               "realtime_factor_min": 1329.0, "realtime_factor_max": 1374.0},
    "codec": {"encode_us_per_frame": 9.5, "decode_us_per_frame": 4.8, "quantise_us_per_frame": 1.1},
    "rig": {"duration_s": 10.0, "bus": "udp_multicast", "jitter_p50_ms": 0.062, "jitter_p99_ms": 0.564,
            "jitter_worst_p99_ms": 9.8, "jitter_worst_message": "BRAKE_STATUS", "latency_p50_ms": 0.84,
            "latency_p99_ms": 1.29, "latency_max_ms": 72.9, "deadline_misses": 38},
    "sweep": {"cases": 40, "cases_per_min_median": {"1": 164.0, "2": 340.0}, "speedup_2_vs_1": 2.10,
              "cpu_parallel_speedup_median": 1.73, "cluster_startup_s": {"1": 1.0, "2": 1.1}},
}  # fmt: skip


@pytest.fixture
def artefacts(tmp_path):
    compare, envelope = tmp_path / "compare", tmp_path / "envelope"
    compare.mkdir()
    envelope.mkdir()
    (compare / "compare.md").write_text(COMPARE_MD)
    (envelope / "summary.md").write_text(SUMMARY_MD)
    (envelope / "exit_share.png").write_bytes(b"\x89PNG fake")
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(BENCH))
    return compare, envelope, bench


def test_results_page_is_assembled_from_the_artefacts(artefacts):
    from hil.artefacts.results_page import results_page

    compare, envelope, bench = artefacts
    page = results_page(compare, envelope, bench, commit="abc1234", date="2026-12-17")
    lines = page.splitlines()
    assert lines[0].startswith("# Measured"), lines[0]
    assert "[README](../README.md)" in page and "[results.md](results.md)" in page
    # the stamp names exactly the files read: the heat map the folder has, not the one it lacks
    stamp = " ".join(page[page.index("Generated on"):].split("\n\n", 1)[0].split())
    assert "2026-12-17 at commit `abc1234`" in stamp and "uncommitted" not in stamp
    for used in (compare / "compare.md", envelope / "summary.md", envelope / "exit_share.png", bench):
        assert f"`{used}`" in stamp, used
    assert "max_abs_lateral.png" not in stamp
    # the compare section titled from compare.md's own title line; its table kept, not the line
    assert f"## paper 0.9/0.3, from `{compare}`" in page and "# paper 0.9/0.3\n" not in page
    assert "| mpc | False | 0.020 |" in page
    # the inputs' text kept, their headings moved under the page's sections
    assert "| 1 | mpc | 88.6% (936/1056) | 120 | 0 | 24.07 |" in page
    assert "### Campaign envelope" in page and "#### Ranking: share of the envelope" in page
    assert page.index("## paper 0.9/0.3") < page.index("## The envelope") < page.index("## Benchmark figures")
    # the heat map the folder has, linked under its docs name; the one it lacks, not
    assert "](envelope-exit-share.png)" in page and "envelope-max-abs-lateral.png" not in page
    # the bench figures as tables
    assert "| SIL `mpc` | 53 (35-56) | 0.04 | 47 | 3.4 % | 13 % | 46.6 ms | 0.57 us | 162 / 277 us |" in page
    assert "| JSBSim 1.3.3 `737`, dt 8.33 ms | 1347 (1329-1374) | 1 |" in page
    assert "9.5 / 4.8 / 1.1 us" in page and "164 / 340 cases per minute" in page and "38 deadline misses" in page
    assert "0.062 / 0.564 ms (worst p99: BRAKE_STATUS, 9.8 ms)" in page
    # no folder here records a command, nor does a bench file: the chain is hil results alone
    assert f"hil results --compare {compare} --envelope {envelope} --bench {bench}\n" in page
    assert "not remade" in page


def test_results_page_from_a_compare_alone(artefacts):
    from hil.artefacts.results_page import results_page

    compare, _, _ = artefacts
    page = results_page(compare, commit="abc1234", date="2026-12-17", dirty=True)
    assert "| mpc | False | 0.020 |" in page
    assert "## The envelope" not in page and "## Benchmark figures" not in page and "summary.md" not in page
    assert f"from `{compare / 'compare.md'}`." in " ".join(page.split())
    assert "(the working tree had uncommitted changes)" in page


def test_results_page_takes_two_compares_each_its_own_section(artefacts, tmp_path):
    from hil.artefacts.results_page import results_page

    study, _, _ = artefacts
    rig = tmp_path / "rig"
    rig.mkdir()
    (rig / "compare.md").write_text(COMPARE_MD.replace("0.020", "0.002"))
    made = {study: "hil compare --scenario paper-0.9-0.3 --study-brakes --out runs/study",
            rig: "hil compare --scenario paper-0.9-0.3 --out runs/rig"}  # fmt: skip
    for folder, command in made.items():
        (folder / ".hil-run.json").write_text(json.dumps({"run_id": "r", "command": command}))
    out = tmp_path / "docs" / "measured.md"
    page = results_page([study, rig], out=out, commit="abc1234", date="2026-12-17")
    first, second = page.index(f"## paper 0.9/0.3, from `{study}`"), page.index(f"## paper 0.9/0.3, from `{rig}`")
    assert first < page.index("| mpc | False | 0.020 |") < second < page.index("| mpc | False | 0.002 |")
    # the command that regenerates the page, verbatim on one line of a code block
    chain = (f"{made[study]} && {made[rig]} && hil results --compare {study} --compare {rig} --out {out}")
    assert f"```sh\n{chain}\n```" in page
    assert "not remade" not in page  # every input says how it was made
    assert f"written by `{made[study]}`" in " ".join(page.split())
    stamp = " ".join(page[page.index("Generated on"):].split("\n\n", 1)[0].split())
    assert stamp.endswith(f"from `{study / 'compare.md'}` and `{rig / 'compare.md'}`.")


def test_results_page_takes_a_rig_bench_and_missing_parts(artefacts, tmp_path):
    from hil.artefacts.results_page import results_page

    compare, envelope, _ = artefacts
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps({"scenario": "paper 0.9/0.3", "repeat": 2, "duration_s": 20.0, "bus": "udp_multicast",
                               "median": {"deadline_misses": 45.5, "latency_p99_ms": 2.1},
                               "runs": [{"deadline_misses": 43, "latency_p99_ms": 1.98},
                                        {"deadline_misses": 48, "latency_p99_ms": 2.25}]}))  # fmt: skip
    page = results_page(bench=rig, commit="x", date="d")
    assert "| deadline misses | 46 | 43 - 48 |" in page and "| sensor-to-command latency p99 | 2.10 ms | 1.98 ms - 2.25 ms |" in page
    assert "compare.md" not in page and "## The envelope" not in page
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps({**BENCH, "jsbsim": None, "rig": None, "sweep": None}))
    page = results_page(compare, envelope, partial, commit="x", date="d")
    assert "not installed" in page and "not run (`--rig-duration 0`)" in page and "not run (`--sweep-repeat 0`)" in page


def test_results_page_names_a_missing_input(artefacts, tmp_path):
    from hil.artefacts.results_page import results_page
    from hil.errors import ConfigError

    compare, envelope, bench = artefacts
    with pytest.raises(ConfigError, match="summary.md: file: expected"):
        results_page(compare, tmp_path / "nowhere", bench)
    with pytest.raises(ConfigError, match="compare.md: file: expected"):
        results_page([compare, tmp_path / "nowhere"])
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ConfigError, match="not JSON"):
        results_page(compare, envelope, tmp_path / "bad.json")
    with pytest.raises(ConfigError, match="at least one"):
        results_page()


def test_hil_results_errors_are_one_line_naming_the_file(artefacts, tmp_path):
    compare, _, _ = artefacts
    missing = tmp_path / "nowhere"
    p = hil("results", "--compare", str(compare), "--compare", str(missing), timeout=120)
    assert p.returncode == 2 and p.stderr.splitlines() == [
        f"hil results: error: {missing / 'compare.md'}: file: expected a hil compare folder's compare.md, got no such file"], p.stderr
    p = hil("results", "--out", str(tmp_path / "page.md"), timeout=120)
    err = p.stderr.splitlines()
    assert p.returncode == 2 and len(err) == 1 and "--compare, --envelope, --bench" in err[0] and "at least one" in err[0], err
    assert not (tmp_path / "page.md").exists()


def test_results_stamp_commit_is_this_checkout_or_unknown(tmp_path):
    from hil.artefacts.results_page import git_commit, git_dirty

    assert git_commit(tmp_path) == "unknown"  # not a checkout
    assert git_dirty(tmp_path) is None
    here = git_commit()
    assert here == "unknown" or re.fullmatch(r"[0-9a-f]{4,40}", here), here


def test_hil_results_writes_the_page_and_its_figures(artefacts, tmp_path):
    compare, envelope, bench = artefacts
    docs = tmp_path / "docs"
    docs.mkdir()
    p = hil("results", "--compare", str(compare), "--envelope", str(envelope), "--bench", str(bench),
            "--out", str(docs / "measured.md"), timeout=120, ok=True)  # fmt: skip
    page = (docs / "measured.md").read_text()
    assert page.startswith("# Measured") and (docs / "envelope-exit-share.png").read_bytes() == b"\x89PNG fake"
    assert f"--out {docs / 'measured.md'}\n" in page
    assert "page: " in p.stdout
    # a compare alone: the page, and no figure to copy
    p = hil("results", "--compare", str(compare), "--out", str(tmp_path / "alone.md"), timeout=120, ok=True)
    assert "figure:" not in p.stdout and "| mpc | False | 0.020 |" in (tmp_path / "alone.md").read_text()