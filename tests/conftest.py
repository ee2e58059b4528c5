"""Shared helpers: the CLI runner, random grasps on random convex shapes, and the cvxpy oracle."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

# The longest test files first (seconds of one worker, from `pytest --durations=0`): xdist
# hands out whole files in this order (the Makefile's `--dist loadfile --no-loadscope-reorder`),
# so the files that start last are short ones and both workers finish together. Files not
# listed follow in collection order; a stale order only costs balance, never a test.
LONGEST_FIRST = (
    "test_readme.py", "test_hold.py", "test_shadow.py", "test_init_search.py", "test_notebooks.py",
    "test_objects.py", "test_point_cloud.py", "test_batch.py", "test_contracts.py", "test_batch_ray.py",
    "test_mesh_surface.py", "test_cameras.py", "test_hands.py", "test_gfo_certified.py",
    "test_benchmarks.py", "test_systems.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: a file keeps its order


def run_cli(*args, stdin: str | None = None, timeout: float = 120):
    """Run ``sgi-drake ARGS`` in a fresh interpreter (the real entry point), capturing text."""
    return subprocess.run([sys.executable, "-m", "sgi_drake.cli", *map(str, args)], input=stdin,
                          capture_output=True, text=True, timeout=timeout)


def cli(*args, stdin: str | None = None) -> subprocess.CompletedProcess:
    """``sgi-drake ARGS`` called in this interpreter (``sgi_drake.cli.main``, what the entry
    point runs), capturing what it prints and its exit code; the signal handlers it installs
    are put back. For the tests of what a command refuses: a fresh interpreter's start
    (~1.2 s of pydrake, numba and kernel loading) would cost more than the check itself. What
    needs a process of its own (signals, exit codes of the script, a fast start) uses run_cli."""
    import contextlib
    import io
    import signal

    from sgi_drake.cli import main

    handlers = {signum: signal.getsignal(signum) for signum in (signal.SIGTERM, signal.SIGINT)}
    # Streams with a binary buffer beneath, as sys.stdout has (``gfo`` writes bytes to it).
    out, err = (io.TextIOWrapper(io.BytesIO(), encoding="utf-8", write_through=True) for _ in range(2))
    stdin_before = sys.stdin
    sys.stdin = io.StringIO(stdin or "")
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exit:  # argparse's refusals
                code = exit.code if isinstance(exit.code, int) else 1
    finally:
        sys.stdin = stdin_before
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    text = [stream.buffer.getvalue().decode() for stream in (out, err)]
    return subprocess.CompletedProcess(list(args), code, *text)


def interruptible() -> None:
    """``preexec_fn`` of a child the test will interrupt: SIGINT back to its default. A child
    inherits an ignored SIGINT (from a test worker or runner that ignores it), and Python, and
    sgi-drake after it, then keep Ctrl-C ignored as nohup asks: such a child would run on."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def random_convex_grasp(rng: np.random.Generator, num_contacts: int):
    """Contacts on a random ellipsoid (a convex shape), inward normals, random load."""
    from sgi_drake.grasp import Grasp

    axes = rng.uniform(0.02, 0.08, size=3)
    directions = rng.normal(size=(num_contacts, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # Point on the ellipsoid x²/a² + … = 1 along each direction; normal ∝ ∇ = x/a².
    scale = 1.0 / np.sqrt(np.sum((directions / axes) ** 2, axis=1))
    positions = directions * scale[:, None]
    normals = -positions / axes**2
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    gravity = rng.normal(size=3)
    gravity *= 9.81 / np.linalg.norm(gravity)
    return Grasp.from_normals(
        positions, normals, mass=rng.uniform(0.05, 1.0), gravity=gravity,
        friction=rng.uniform(0.3, 1.2), p_OCm=rng.normal(scale=0.005, size=3),
    )


def cvxpy_gfo(G: np.ndarray, w_ext: np.ndarray, friction: np.ndarray):
    """The same GFO in cvxpy + Clarabel: (status, F, f (nc, 3), λ, μ).

    Solved in units where the load and the moment arms are about 1 (Clarabel's
    tolerances are absolute): w_ext/‖w_ext‖, torque rows divided by L = max |G_torque|;
    scaled back, F and f by ‖w_ext‖, the torque part of λ by 1/L.
    """
    import cvxpy as cp

    load = float(np.linalg.norm(w_ext))
    arm = float(np.abs(G[3:]).max()) or 1.0
    row_scale = np.repeat([1.0, 1.0 / arm], 3)
    G, w_ext = G * row_scale[:, None], w_ext * row_scale / load
    nc = G.shape[1] // 3
    f = cp.Variable((nc, 3))
    equilibrium = G @ cp.reshape(f, (3 * nc,), order="C") + w_ext == 0
    cones = [cp.SOC(friction[i] * f[i, 2], f[i, :2]) for i in range(nc)]
    problem = cp.Problem(cp.Minimize(cp.norm(f[:, 2])), [equilibrium, *cones])
    try:
        problem.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    except cp.error.SolverError:  # Clarabel gave up at these tolerances: ask again at its defaults
        problem.solve(solver="CLARABEL")
    if problem.status not in ("optimal", "optimal_inaccurate"):
        return problem.status, None, None, None, None
    mu = np.array([float(np.ravel(c.dual_value[0])[0]) for c in cones])
    lam = row_scale * np.asarray(equilibrium.dual_value)
    return problem.status, load * problem.value, load * f.value, lam, mu


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def assert_browser_shows_a_scene(page, tmp_path):
    """Open the recorded HTML ``page`` offline in headless Chromium and check that the
    screenshot shows a scene (not a blank page); returns the screenshot's path."""
    import os
    import shutil

    import matplotlib.image

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail(".ci/run should have installed chromium")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    shot = tmp_path / "shot.png"
    # Chromium ≥ 137 needs --enable-unsafe-swiftshader for WebGL without a GPU.
    subprocess.run([browser, "--headless", "--no-sandbox", "--use-angle=swiftshader",
                    "--enable-unsafe-swiftshader",
                    "--host-resolver-rules=MAP * ~NOTFOUND", "--disable-background-networking",
                    "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600",
                    "--virtual-time-budget=15000", f"--screenshot={shot}", page.as_uri()],
                   capture_output=True, timeout=180, check=False)
    assert shot.exists(), "no screenshot"
    image = matplotlib.image.imread(shot)[..., :3]
    # A blank page is one colour; the scene has the grey background plus the hand, the object
    # and the lines in other colours.
    colours = np.unique((image * 255).astype(int).reshape(-1, 3), axis=0)
    background = np.median(image.reshape(-1, 3), axis=0)
    differs = np.abs(image - background).sum(axis=2) > 0.1
    assert len(colours) > 50 and differs.mean() > 0.02, (len(colours), differs.mean())
    return shot
