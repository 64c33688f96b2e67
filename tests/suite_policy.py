"""The suite's rules, as a pytest plugin (``tests/conftest.py`` loads it):

- **Every required package is there.** The project's dependencies and its ``test`` extra, read
  from the installed distribution's own metadata, are checked before anything is collected; a
  missing one stops the suite with its name (a broken install is not a row of skips).
- **On CI a skip is a failure** (``CI=true``): a green run means every tier ran. Only a test
  marked ``beyond_ci`` (a condition no CI machine of this kind can meet, such as a kernel with
  CAN or a real ``can0``) may skip there, and its reason is listed in ``./rig test``'s summary.
- **No test times itself.** hypothesis's per-example deadline is off for the whole suite.
- **Real time runs alone.** A test that drives the rig on the wall clock is marked
  ``realtime``; ``./rig test`` runs those in a serial pass of their own, after the parallel
  one, so no other test shares the machine with them. ``hil`` started from a test with
  ``--mode realtime`` by a test not so marked fails it at once, naming the marker.
- **A shared run is made once.** A test that reads a module- or session-scoped fixture of this
  suite is put in that fixture's xdist group, so under ``-n 2 --dist loadgroup`` the run it
  reads is made by one worker and judged by every test that needs it.
"""

from __future__ import annotations

import importlib.metadata
import os
import re

import pytest

DISTRIBUTION = "aog-hil-rig"
EXTRAS = {"test"}  # the extras ./rig installs


def required_distributions() -> list[str]:
    """The distributions the installed project requires, with its ``test`` extra: names only."""
    try:
        reqs = importlib.metadata.requires(DISTRIBUTION) or []
    except importlib.metadata.PackageNotFoundError:
        return []  # run from a tree that was never installed: nothing to hold it to
    names = []
    for req in reqs:
        name, _, marker = req.partition(";")
        extra = re.search(r"extra\s*==\s*['\"]([^'\"]+)['\"]", marker)
        if extra and extra.group(1) not in EXTRAS:
            continue
        names.append(re.split(r"[\s\[<>=!~(]", name.strip(), maxsplit=1)[0])
    return names


def missing_distributions() -> list[str]:
    missing = []
    for name in required_distributions():
        try:
            importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            missing.append(name)
    return missing


def on_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def pytest_configure(config):
    if config.pluginmanager.hasplugin("hypothesispytest"):  # left out in the micro-VM's tier
        from hypothesis import settings

        # hypothesis's deadline is a wall-clock time the test measures itself: the first example
        # of a test that loads numba's kernels took 382 ms against its 200 ms on a loaded host
        settings.register_profile("rig", deadline=None)
        settings.load_profile("rig")
    config.addinivalue_line("markers", "realtime: drives the rig on the wall clock; ./rig test runs these alone, serially")
    config.addinivalue_line("markers", "beyond_ci(reason): needs what no CI machine of this kind has; the only skip CI allows")


def pytest_sessionstart(session):
    missing = missing_distributions()
    if missing:
        raise pytest.UsageError(
            f"required package(s) not installed: {', '.join(missing)} (pyproject.toml's dependencies of {DISTRIBUTION}); "
            "./rig installs them, or pip install -e '.[test]'"
        )


def _shared_fixture_group(item) -> str | None:
    """The xdist group of the first module- or session-scoped fixture of this suite that
    ``item`` reads: its module's path, or the session fixture's name."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for name in info.names_closure:
        defs = info.name2fixturedefs.get(name)
        if not defs:
            continue
        fd = defs[-1]
        if not fd.baseid:
            continue  # a plugin's (pytest's tmp_path_factory...): not a run of this suite
        if fd.scope == "module":
            return item.nodeid.split("::", 1)[0]
        if fd.scope in ("session", "package"):
            return f"session-{name}"
    return None


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None and (group := _shared_fixture_group(item)):
            item.add_marker(pytest.mark.xdist_group(group))


_current: list = [None]  # the test running now (for the realtime guard in tests.conftest.hil)


@pytest.fixture(autouse=True)
def _remember_the_test(request):
    _current[0] = request.node
    yield
    _current[0] = None


def require_realtime_marker(argv) -> None:
    """Fail the running test if it starts the rig in real time without the ``realtime`` marker."""
    argv = [str(a) for a in argv]
    realtime = any(a == "--mode" and b == "realtime" for a, b in zip(argv, argv[1:], strict=False)) or "--mode=realtime" in argv
    item = _current[0]
    if realtime and item is not None and item.get_closest_marker("realtime") is None:
        pytest.fail(f"{item.nodeid} runs hil {argv[0]} --mode realtime but is not marked realtime "
                    "(pytest.mark.realtime): it would share the machine with the parallel pass", pytrace=False)  # fmt: skip


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if not (rep.skipped and on_ci()) or hasattr(rep, "wasxfail") or item.get_closest_marker("beyond_ci"):
        return
    reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) and len(rep.longrepr) == 3 else str(rep.longrepr)
    rep.outcome = "failed"
    rep.longrepr = f"CI=true: a skip is a failure (every tier must run), and this test skipped: {reason}"
