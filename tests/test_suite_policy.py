"""The suite's own rules (``tests/suite_policy.py``), each held by a real pytest run of a small
test file in a child process: a skip fails on CI unless marked ``beyond_ci``, a missing required
package stops the suite naming it, an unmarked real-time run fails its test, and a test of a
shared fixture lands in its xdist group."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from tests.conftest import REPO

SKIPS = """
    import pytest

    def test_skipped():
        pytest.skip("no chromium here")

    @pytest.mark.beyond_ci("a real can0")
    def test_skipped_beyond_ci():
        pytest.skip("no can0 on this machine")

    def test_passes():
        import sys

        assert sys.version_info >= (3, 11)  # the project's floor (pyproject.toml): a check that runs and holds
"""


def pytest_on(tmp_path, source: str, *args: str, env: dict | None = None, prelude: str = "") -> subprocess.CompletedProcess:
    """``pytest`` on one file written from ``source``, with the suite's plugin and nothing else of
    this repository's configuration; ``prelude`` runs in the child before pytest starts."""
    (tmp_path / "test_it.py").write_text(textwrap.dedent(source))
    code = f"{prelude}\nimport sys, pytest\nsys.exit(pytest.main(sys.argv[1:]))"
    argv = [sys.executable, "-c", code, "-p", "tests.suite_policy", "-p", "no:cacheprovider", "-c", os.devnull,
            "--rootdir", str(tmp_path), "-rs", str(tmp_path / "test_it.py"), *args]  # fmt: skip
    full_env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=tmp_path, env=full_env)


def test_off_ci_a_skip_is_a_skip(tmp_path):
    p = pytest_on(tmp_path, SKIPS, env={"CI": ""})
    assert p.returncode == 0 and "1 passed, 2 skipped" in p.stdout, p.stdout[-1500:]


def test_on_ci_a_skip_fails_unless_marked_beyond_ci(tmp_path):
    p = pytest_on(tmp_path, SKIPS, env={"CI": "true"})
    assert p.returncode == 1, p.stdout[-1500:]
    assert "1 failed, 1 passed, 1 skipped" in p.stdout, p.stdout[-1500:]
    assert "CI=true: a skip is a failure" in p.stdout and "no chromium here" in p.stdout, p.stdout[-1500:]
    assert "no can0 on this machine" in p.stdout, "the allowed skip's reason is not shown"


def test_a_missing_required_package_stops_the_suite_naming_it(tmp_path):
    # asammdf made absent in the child's view of the installed distributions alone
    prelude = textwrap.dedent("""
        import importlib.metadata as md
        real = md.version
        def version(name):
            if name.lower() == "asammdf":
                raise md.PackageNotFoundError(name)
            return real(name)
        md.version = version
    """)
    p = pytest_on(tmp_path, SKIPS, env={"CI": "true"}, prelude=prelude)
    said = p.stdout + p.stderr
    assert p.returncode not in (0, 1) and "required package(s) not installed: asammdf" in said, said[-1500:]
    assert "passed" not in p.stdout, "tests ran without a required package"


def test_a_realtime_run_outside_the_realtime_pass_fails_its_test(tmp_path):
    source = """
        import pytest
        from tests.suite_policy import require_realtime_marker

        def test_unmarked():
            require_realtime_marker(["run", "--mode", "realtime", "--controller", "lqr"])

        @pytest.mark.realtime
        def test_marked():
            require_realtime_marker(["run", "--mode", "realtime"])

        def test_lockstep():
            require_realtime_marker(["run", "--mode", "lockstep"])
    """
    p = pytest_on(tmp_path, source)
    assert p.returncode == 1 and "1 failed, 2 passed" in p.stdout, p.stdout[-1500:]
    assert "test_unmarked runs hil run --mode realtime but is not marked realtime" in p.stdout, p.stdout[-1500:]


def test_the_tests_of_a_shared_run_share_an_xdist_group(tmp_path):
    source = """
        import pytest

        @pytest.fixture(scope="module")
        def run():
            return 1

        def test_a(run, request):
            print("GROUP", request.node.get_closest_marker("xdist_group").args)

        def test_b(run, request):
            print("GROUP", request.node.get_closest_marker("xdist_group").args)

        def test_alone(request):
            print("GROUP", request.node.get_closest_marker("xdist_group"))
    """
    p = pytest_on(tmp_path, source, "-s")
    groups = ["GROUP" + line.split("GROUP", 1)[1].rstrip(".") for line in p.stdout.splitlines() if "GROUP" in line]
    assert p.returncode == 0 and groups == ["GROUP ('test_it.py',)"] * 2 + ["GROUP None"], p.stdout[-1500:]
