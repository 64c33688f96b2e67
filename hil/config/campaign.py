"""Campaigns: one TOML file names a base scenario, the controllers and the axes of an envelope.

    base = "paper-0.9-0.3"                  # a builtin scenario name or a scenario file
    controllers = ["lqr", "mpc"]
    [set]                                   # optional: fixed overrides of the base scenario
    "model.weathercock" = true
    [grid]                                  # every combination; keys are scenario keys
    "surface.mu_right" = [0.1, 0.2, 0.3]
    [montecarlo]                            # optional; crossed with the grid
    samples = 20
    seed = 7
    "aircraft.mass_kg" = { uniform = [55000.0, 66000.0] }
    "initial.heading_deg" = { normal = [0.0, 1.0] }   # mean, standard deviation

A case is one grid point x one Monte-Carlo sample x one controller. Each case's scenario is
built through ``hil.config.scenario.parse_scenario`` from the base file's TOML with the case's values
written in, so the scenario's own keys and bounds apply, unchanged, to every case.

**Out-of-bounds draws are rejected at load**, with the sample, key, value and bound on one line.
The draws are a pure function of the seed, so the whole campaign is known before anything runs:
clipping would pile probability onto the bound and silently bias the envelope's shares, and a
"failed" case would mix "the model cannot run this" into "the controller lost the runway". The
fix is in the file: narrow the distribution (or use ``uniform`` inside the bounds).

Draws are per key from its own stream, ``numpy.random.default_rng([seed, crc32(key)])``, so
adding, removing or reordering one key leaves the other keys' draws as they were.

Case ids are the first 16 hex digits of the SHA-256 of the case's complete scenario document
(the base with every value written in) and its controller, as canonical JSON: the same physics
and controller give the same id in any campaign, and so a result already on disk is reused.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.config.reader import BUILTIN_PREFIX, Reader, builtins, parse_toml, read_source
from hil.config.scenario import Scenario, builtin_names, parse_scenario
from hil.errors import ConfigError, Said
from hil.plugins import resolve

_TOP_KEYS = ("base", "controllers", "set", "grid", "montecarlo", "name")
_MC_KEYS = ("samples", "seed")
_DISTRIBUTIONS = ("uniform", "normal")
MAX_CASES = 100_000  # a typo (samples = 1e6) should be an error, not a week of computing


@dataclass(frozen=True)
class Distribution:
    kind: str  # "uniform" (lo, hi) or "normal" (mean, standard deviation)
    a: float
    b: float

    def draw(self, seed: int, key: str, n: int) -> list[float]:
        rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
        values = rng.uniform(self.a, self.b, n) if self.kind == "uniform" else rng.normal(self.a, self.b, n)
        return [float(v) for v in values]


@dataclass(frozen=True)
class Case:
    """One closed loop to run: the scenario with this case's values, and a controller."""

    case_id: str
    controller: str
    point: int  # index of the grid point, in the order of the grid's combinations
    sample: int | None  # Monte-Carlo sample index, None without [montecarlo]
    params: tuple[tuple[str, Any], ...]  # (scenario key, value) of every axis, grid first
    scenario: Scenario
    physics: str = ""  # digest of the scenario alone: the same for every controller of the point
    options: tuple[tuple[str, Any], ...] = ()  # what the case's runner takes besides (the oracle's iteration limit)


@dataclass(frozen=True)
class Campaign:
    source: str  # the file as given, or "builtin:<stem>"
    name: str
    base: str
    controllers: tuple[str, ...]
    fixed: tuple[tuple[str, Any], ...]  # [set]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    distributions: tuple[tuple[str, Distribution], ...]
    samples: int  # 0 without [montecarlo]
    seed: int
    fingerprint: str  # of the campaign's content and the base scenario's: resume only when equal
    cases: tuple[Case, ...]

    @property
    def grid_keys(self) -> list[str]:
        """Every scenario key of the grid, one each (a zipped axis "a,b" gives a and b)."""
        return [k for axis, _ in self.grid for k in axis.split(",")]

    def grid_values(self, key: str) -> list:
        """The values ``key`` takes on the grid, sorted (a zipped axis's, each once)."""
        for axis, values in self.grid:
            keys = axis.split(",")
            if key in keys:
                i = keys.index(key)
                return sorted({v[i] if len(keys) > 1 else v for v in values})
        raise KeyError(key)

    @property
    def mc_keys(self) -> list[str]:
        return [k for k, _ in self.distributions]


def builtin_campaigns() -> list[str]:
    return builtins("campaigns")


def load_campaign(name_or_path: str) -> Campaign:
    """Read, validate and expand a campaign; every case's scenario is built here, before any run."""
    source, text = read_source(name_or_path, "campaigns", "campaign")
    return parse_campaign(parse_toml(source, text), source)


def parse_campaign(data: dict, source: str) -> Campaign:
    """The campaign in ``data`` (a parsed TOML document from ``source``), every case expanded."""
    r = _CampaignReader(data, source)
    for k in data:
        if k not in _TOP_KEYS:
            r.fail(k, f"a key of the top level (one of: {', '.join(_TOP_KEYS)})", "an unknown key")
    base_source, base_doc = r.base()
    ctrls = r.controllers()
    fixed = r.fixed()
    grid = r.grid()
    samples, seed, dists = r.montecarlo()
    n = math.prod(len(v) for _, v in grid) * max(samples, 1) * len(ctrls)
    if n > MAX_CASES:
        r.fail("grid", f"at most {MAX_CASES} cases (grid points x samples x controllers)", n)
    cases = r.cases(base_source, base_doc, ctrls, fixed, grid, (samples, seed, dists))
    content = json.dumps({"campaign": data, "base": base_doc}, sort_keys=True, default=str)
    return Campaign(
        source=source,
        name=str(data.get("name") or Path(source.removeprefix(BUILTIN_PREFIX)).stem),
        base=data["base"],
        controllers=tuple(ctrls),
        fixed=tuple(fixed),
        grid=tuple(grid),
        distributions=tuple(dists),
        samples=samples,
        seed=seed,
        fingerprint=hashlib.sha256(content.encode()).hexdigest(),
        cases=tuple(cases),
    )


class _CampaignReader:
    """One reader per table of a campaign file; each refusal names the file, key and value."""

    def __init__(self, data: dict, source: str):
        self.data, self.source = data, source
        self.fail = functools.partial(Reader(source).fail, as_is=True)  # a campaign shows the arrays it refuses
        self.seen: dict[str, str] = {}  # scenario key -> the campaign table that sets it

    def base(self) -> tuple[str, dict]:
        """The base scenario's source and its TOML document (a file beside the campaign too)."""
        base = self.data.get("base")
        if not isinstance(base, str) or not base:
            self.fail("base", "a builtin scenario name or a scenario file", base if base is not None else "nothing")
        path = base
        if base not in builtin_names() and not Path(base).is_absolute() and not self.source.startswith(BUILTIN_PREFIX):
            path = str(Path(self.source).parent / base)  # a file next to the campaign, wherever hil runs
        base_source, base_text = read_source(path, "scenarios", "scenario")
        return base_source, parse_toml(base_source, base_text)

    def controllers(self) -> list[str]:
        ctrls = self.data.get("controllers")
        if not isinstance(ctrls, list) or not ctrls or not all(isinstance(c, str) for c in ctrls):
            self.fail("controllers", "a non-empty array of controller names", ctrls)
        resolved = []
        for c in ctrls:
            try:
                resolved.append(resolve(c, f"{self.source}: controllers").spec)  # a plugin too, as the workers resolve it
            except ConfigError as exc:
                raise ConfigError(self.source, "controllers", exc.expected, exc.got) from None
        if len(set(resolved)) != len(resolved):
            self.fail("controllers", "each controller once", ctrls)
        return resolved

    def table(self, name: str) -> dict:
        t = self.data.get(name, {})
        if not isinstance(t, dict):
            self.fail(name, f"a table, written [{name}]", t)
        return t

    def claim(self, section: str, key: str) -> None:
        if key.count(".") != 1:
            self.fail(f'{section}."{key}"', 'a scenario key "table.key", e.g. "surface.mu_right"', key)
        if key in self.seen:
            self.fail(f'{section}."{key}"', f"a key set in one table only (also in [{self.seen[key]}])", key)
        self.seen[key] = section

    def fixed(self) -> list[tuple[str, Any]]:
        """[set]: (key, value) written into every case."""
        for key in self.table("set"):
            self.claim("set", key)
        return list(self.table("set").items())

    def grid(self) -> list[tuple[str, tuple]]:
        """[grid]: (axis, values). "a,b" = [[a1, b1], [a2, b2]] is several keys that move
        together, one axis (e.g. the mu pairs of an envelope, both orientations of a split)."""
        grid = []
        for key, values in self.table("grid").items():
            keys = [k.strip() for k in key.split(",")]
            for k in keys:
                self.claim("grid", k)
            if not isinstance(values, list) or not values:
                self.fail(f'grid."{key}"', "a non-empty array of values", values)
            if len(keys) > 1:
                if not all(isinstance(v, list) and len(v) == len(keys) for v in values):
                    self.fail(f'grid."{key}"', f"an array of [{', '.join(keys)}] arrays, {len(keys)} values each", values)
                values = [tuple(v) for v in values]
            if len(set(map(repr, values))) != len(values):
                self.fail(f'grid."{key}"', "each value once", values)
            grid.append((",".join(keys), tuple(values)))
        return grid

    def montecarlo(self) -> tuple[int, int, list[tuple[str, Distribution]]]:
        """[montecarlo]: samples, seed and (key, distribution); 0, 0, [] without it."""
        mc = self.table("montecarlo")
        if not mc:
            return 0, 0, []
        samples, seed = mc.get("samples"), mc.get("seed")
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            self.fail("montecarlo.samples", "a whole number >= 1", samples)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            self.fail("montecarlo.seed", "a whole number >= 0 (the draws repeat for the same seed)", seed)
        dists = []
        for key, spec in mc.items():
            if key not in _MC_KEYS:
                self.claim("montecarlo", key)
                dists.append((key, _distribution(spec, f'montecarlo."{key}"', self.fail)))
        if not dists:
            self.fail("montecarlo", 'at least one distribution, e.g. "aircraft.mass_kg" = { uniform = [55000.0, 66000.0] }',
                      "only samples and seed")  # fmt: skip
        return samples, seed, dists

    def cases(self, base_source: str, base_doc: dict, ctrls, fixed, grid, mc) -> list[Case]:
        """Every grid point x sample x controller, each point's scenario built (and so checked) once."""
        samples, seed, dists = mc
        draws = {k: d.draw(seed, k, samples) for k, d in dists}
        cases = []
        for p_index, point in enumerate(itertools.product(*[v for _, v in grid])):
            for s in range(samples) if samples else [None]:
                params = tuple(_axis_params(grid, point)) + tuple((k, draws[k][s]) for k, _ in dists)
                doc = copy.deepcopy(base_doc)
                for key, value in (*fixed, *params):
                    tbl, field = key.split(".")
                    if tbl in doc and not isinstance(doc[tbl], dict):
                        self.fail(f'{self.seen[key]}."{key}"', f"a key inside a scenario table ([{tbl}] is not a table)", key)
                    doc.setdefault(tbl, {})[field] = value
                where = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in params)
                scenario = _build(doc, self.source, base_source, self.seen, where, s)
                canon = json.dumps(doc, sort_keys=True, separators=(",", ":"))
                physics = hashlib.sha256(canon.encode()).hexdigest()[:16]
                for c in ctrls:
                    digest = hashlib.sha256(f"{canon}|{c}".encode()).hexdigest()[:16]
                    cases.append(Case(digest, c, p_index, s, params, scenario, physics))
        return cases


def _axis_params(grid, point):
    """(key, value) of every scenario key at one grid point, zipped axes unpacked."""
    for (axis, _), value in zip(grid, point, strict=True):
        keys = axis.split(",")
        yield from zip(keys, value, strict=True) if len(keys) > 1 else [(axis, value)]


def _distribution(spec: Any, key: str, fail) -> Distribution:
    if not isinstance(spec, dict) or len(spec) != 1:
        fail(key, "one distribution, { uniform = [lo, hi] } or { normal = [mean, sd] }", spec)
    (kind, args), = spec.items()
    if kind not in _DISTRIBUTIONS:
        fail(key, f"a distribution of: {', '.join(_DISTRIBUTIONS)}", kind)
    if (not isinstance(args, list) or len(args) != 2
            or not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in args)):
        fail(f"{key}.{kind}", "two finite numbers", args)  # fmt: skip
    a, b = map(float, args)
    if kind == "uniform" and not a < b:
        fail(f"{key}.uniform", "[lo, hi] with lo < hi", args)
    if kind == "normal" and not b > 0:
        fail(f"{key}.normal", "[mean, sd] with sd > 0", args)
    return Distribution(kind, a, b)


def _build(doc: dict, source: str, base_source: str, seen: dict[str, str], where: str, sample: int | None) -> Scenario:
    """The case's scenario; a rejection names the campaign table and key that set the value."""
    try:
        return parse_scenario(doc, base_source)
    except ConfigError as e:
        section = seen.get(e.key)
        key = f'{section}."{e.key}"' if section else f"{e.key} (of the base scenario {base_source})"
        case = f"sample {sample}: " if sample is not None and section == "montecarlo" else ""
        at = f" at {where}" if where else ""
        raise ConfigError(source, key, f"{e.expected}{at}", Said(f"{case}{e.got!r}")) from None
