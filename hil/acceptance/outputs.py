"""What ``hil test`` leaves: ``verdicts.json``, JUnit XML (one testcase per check, the
requirement id as a property, a failure message with the measured value, the limit and the
unit) and a report, ``report.md`` and ``report.html``: the requirements and their verdicts,
each check's plot, links to its run folder."""

from __future__ import annotations

import html
import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from hil.acceptance.runner import Verdict
from hil.artefacts.tables import markdown_table
from hil.config.spec import Spec


def counts(verdicts: list[Verdict]) -> dict[str, int]:
    return {k: sum(v.verdict == k for v in verdicts) for k in ("pass", "fail", "error", "skipped")}


def write_verdicts(spec: Spec, verdicts: list[Verdict], path: Path, *, mode: str, run_id: str) -> Path:
    doc = {"spec": spec.name, "source": spec.source, "mode": mode, "run_id": run_id, "counts": counts(verdicts),
           "verdicts": [v.as_dict() for v in verdicts]}  # fmt: skip
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def write_junit(spec: Spec, verdicts: list[Verdict], path: Path, *, mode: str) -> Path:
    n = counts(verdicts)
    suites = ET.Element("testsuites", name=spec.name, tests=str(len(verdicts)), failures=str(n["fail"]), errors=str(n["error"]),
                        skipped=str(n["skipped"]), time=f"{sum(v.seconds for v in verdicts):.3f}")  # fmt: skip
    suite = ET.SubElement(suites, "testsuite", name=f"{spec.name} ({mode})", tests=str(len(verdicts)), failures=str(n["fail"]),
                          errors=str(n["error"]), skipped=str(n["skipped"]), time=f"{sum(v.seconds for v in verdicts):.3f}")  # fmt: skip
    for v in verdicts:
        case = ET.SubElement(suite, "testcase", classname=f"{spec.name}.{v.requirement}", name=v.name, time=f"{v.seconds:.3f}")
        props = ET.SubElement(case, "properties")
        for key, value in (("requirement", v.requirement), ("requirement_text", v.text), ("scenario", v.scenario),
                           ("controller", v.controller), ("mode", v.mode), ("brakes", v.brakes), ("run_folder", v.folder)):  # fmt: skip
            ET.SubElement(props, "property", name=key, value=str(value))
        for j in v.judged:
            ET.SubElement(props, "property", name=f"measured: {j.predicate}", value=j.line())
        if v.verdict == "fail":
            ET.SubElement(case, "failure", message=v.failures(), type="requirement").text = _detail(v)
        elif v.verdict == "error":
            ET.SubElement(case, "error", message=v.why, type="run").text = _detail(v)
        elif v.verdict == "skipped":
            ET.SubElement(case, "skipped", message=v.why)
    ET.indent(suites)
    ET.ElementTree(suites).write(path, encoding="utf-8", xml_declaration=True)
    return path


def _detail(v: Verdict) -> str:
    return "\n".join([f"{v.requirement}: {v.text}", *(("PASS " if j.passed else "FAIL ") + j.line() for j in v.judged),
                      f"run folder: {v.folder}"])  # fmt: skip


def _plot(v: Verdict, base: Path) -> str | None:
    for candidate in (Path(v.folder) / "plot.png", Path(v.folder) / "run" / "plot.png"):
        if candidate.exists():
            return os.path.relpath(candidate, base)
    return None


def _measured(v: Verdict) -> list[str]:
    """Each predicate's line, marked with its own outcome: in a check of several, which one failed."""
    return [f"{'pass' if j.passed else 'FAIL'}: {j.line()}" for j in v.judged]


def write_report(spec: Spec, verdicts: list[Verdict], out: Path, *, mode: str, run_id: str) -> tuple[Path, Path]:
    n = counts(verdicts)
    summary = f"{n['pass']} passed, {n['fail']} failed, {n['error']} errors, {n['skipped']} skipped"
    rows = [(v.requirement, v.text, f"{v.check}: {v.scenario} / {v.controller}", v.verdict.upper(),
             "<br>".join(_measured(v)) or v.why, f"[folder]({os.path.relpath(v.folder, out)})")
            for v in verdicts]  # fmt: skip
    md = [f"# {spec.name}: {summary}", "", f"`{spec.source}` in {mode}, run `{run_id}`.", "",
          markdown_table(("requirement", "text", "check", "verdict", "measured", "run"), rows)]  # fmt: skip
    for v in verdicts:
        plot = _plot(v, out)
        if plot:
            md += [f"## {v.name}: {v.verdict.upper()}", "", f"![{v.name}]({plot})", ""]
    md_path = out / "report.md"
    md_path.write_text("\n".join(md) + "\n")
    html_path = out / "report.html"
    html_path.write_text(_html(spec, verdicts, out, mode, run_id, summary))
    return md_path, html_path


_STYLE = ("body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse}td,th{border:1px solid #bbb;"
          "padding:4px 8px;vertical-align:top}th{background:#eee}.pass{background:#d8f5d8}.fail{background:#f8d0d0}"
          ".error{background:#f8e0b0}.skipped{background:#e8e8e8}img{max-width:900px}")  # fmt: skip


def _html(spec: Spec, verdicts: list[Verdict], out: Path, mode: str, run_id: str, summary: str) -> str:
    e = html.escape
    rows = []
    for v in verdicts:
        measured = "<br>".join(e(line) for line in _measured(v)) or e(v.why)
        link = os.path.relpath(v.folder, out)
        rows.append(f"<tr class='{v.verdict}'><td>{e(v.requirement)}</td><td>{e(v.text)}</td><td>{v.check}: {e(v.scenario)} / "
                    f"{e(v.controller)}</td><td><b>{v.verdict.upper()}</b></td><td>{measured}</td>"
                    f"<td><a href='{e(link)}'>folder</a></td></tr>")  # fmt: skip
    plots = "".join(f"<h2 class='{v.verdict}'>{e(v.name)}: {v.verdict.upper()}</h2><img src='{e(p)}' alt='{e(v.name)}'>"
                    for v in verdicts if (p := _plot(v, out)))  # fmt: skip
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{e(spec.name)}</title><style>{_STYLE}</style></head>"
            f"<body><h1>{e(spec.name)}: {e(summary)}</h1><p><code>{e(spec.source)}</code> in {e(mode)}, run <code>{e(run_id)}"
            "</code></p><table><tr><th>requirement</th><th>text</th><th>check</th><th>verdict</th><th>measured</th><th>run</th>"
            f"</tr>{''.join(rows)}</table>{plots}</body></html>\n")
