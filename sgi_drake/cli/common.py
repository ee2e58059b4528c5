"""What every command shares: exit codes, bad input, loading a scenario, an SGI run with
its progress bar and outputs, and the signal handling."""

from __future__ import annotations

import argparse
import sys

EXIT_OK = 0


EXIT_BAD_INPUT = 2


EXIT_INFEASIBLE = 3


EXIT_SOLVER_FAILED = 4


EXIT_BUSY = 5


EXIT_INTERRUPTED = 130


EPILOG = """exit codes:
  0  success (for `run`: a finished run, whatever its termination reason; for `hold`:
     the check ran, whether or not the object was held)
  2  bad input: unreadable file, malformed JSON/YAML, a missing, unknown or ill-typed
     field, an out-of-range value; the message names the file, line and field
  3  gfo: the single grasp given is infeasible (no force closure for its load);
     init: no feasible grasp was found (the message counts why the draws failed);
     simulate --cameras: SGI cannot start on what the cameras saw (too few points,
     a contact off the cloud or too sparse there)
     (for `hold`, no forces holding the object at the --friction-margin given is exit 2)
  4  gfo: the solver failed on the single grasp given;
     batch: jobs were left without a row because their worker died (--resume runs them)
  5  run/demo: another run is writing the same --out folder now (nothing was done)
  130  interrupted (Ctrl-C or SIGTERM); no half-written output file or folder is left
"""


class InputError(Exception):
    """Bad input: printed as one line on stderr, exit code 2."""


def _read_text(path: str) -> str:
    if path == "-":
        return sys.stdin.read()
    try:
        with open(path, encoding="utf-8") as stream:
            return stream.read()
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None


def _load_scenario(path: str):
    """The scenario at ``path``, with its initial joint angles inside the joint limits."""
    from ..scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(path)
    except ScenarioError as err:
        raise InputError(str(err)) from None
    if scenario.initial_q:
        import numpy as np

        kin = scenario.problem().kinematics
        q = np.asarray(scenario.initial_q)
        bad = np.flatnonzero((q < kin.lower) | (q > kin.upper))
        if bad.size:
            i = int(bad[0])
            raise InputError(f"{path}: initial_q[{i}]: {q[i]:.4g} rad is outside the joint's limits "
                             f"[{kin.lower[i]:.4g}, {kin.upper[i]:.4g}]")
    return scenario


class Progress:
    """A one-line progress bar on stderr (only on a terminal)."""

    def __init__(self, total: int, label: str, enabled: bool):
        self.total, self.label = total, label
        self.enabled = enabled and sys.stderr.isatty()

    def __call__(self, i: int, record) -> None:
        if not self.enabled:
            return
        done = int(30 * i / self.total)
        bar = "#" * done + "." * (30 - done)
        sys.stderr.write(f"\r{self.label} [{bar}] {i}/{self.total} z={record.z:.5g}")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def run_one(scenario, mode: str, out_dir, quiet: bool, max_iterations: int | None = None, extra=None):
    """SGI on ``scenario`` into ``out_dir``, written whole or not at all (``run_directory``);
    ``extra(folder, result)`` may add files to it before it is published."""
    from pathlib import Path

    from ..report import run_directory, verify_final, write_outputs
    from ..sgi import Sgi

    out_dir = Path(out_dir)
    with run_directory(out_dir) as folder:  # OutputError: exit 2, OutputBusy: exit 5 (main)
        total = max_iterations or scenario.sgi.max_iterations
        progress = Progress(total, f"{scenario.name} ({mode})", not quiet)
        sgi = Sgi(scenario, mode, max_iterations, progress)
        try:
            sgi.start()
            if sgi.done:  # the initial grasp already breaks the scenario's margins
                raise InputError(f"{scenario.source or scenario.name}: {sgi.detail}")
            while sgi.step() is not None:
                pass
        finally:
            progress.close()
        result = sgi.result()
        verification = verify_final(scenario, result)
        files = write_outputs(folder, scenario, result, verification)
        if extra is not None:
            extra(folder, result)
    return result, {name: out_dir / path.name for name, path in files.items()}


def _print_result(result, files) -> None:
    i, f = result.initial, result.final
    print(f"{result.scenario} ({result.mode}): {result.termination} after {result.iterations} iterations "
          f"in {result.wall_time_s:.2f} s; z {i.z:.5g} -> {f.z:.5g}, F {i.F:.4g} -> {f.F:.4g} N, "
          f"1/M {i.inv_manipulability:.4g} -> {f.inv_manipulability:.4g}, "
          f"Q {i.joint_limit_measure:.4g} -> {f.joint_limit_measure:.4g}; "
          f"wrote {files['summary'].parent}/")


# Signals: SIGTERM and SIGINT end a command as Ctrl-C does (KeyboardInterrupt: exit 130,
# the atomic writes clean up). While the heavy modules load they are only recorded, then
# raised: a KeyboardInterrupt inside pydrake's C++ module initialisation comes out as
# "ImportError: initialization failed" (measured), a traceback instead of exit 130. One that
# arrives inside a callback from C (numba loading a kernel) is sent again once it has returned.
_SIGNALS = {"deferring": False, "pending": None}


# What each command imports; loaded up front, under the deferral (pydrake's and numba's
# initialisation is what a signal must not interrupt).
_DRAKE_MODULES = ("pydrake.common.value", "pydrake.math", "pydrake.autodiffutils", "pydrake.solvers",
                  "pydrake.geometry", "pydrake.multibody.tree", "pydrake.multibody.math",
                  "pydrake.multibody.plant", "pydrake.multibody.parsing",
                  "pydrake.multibody.inverse_kinematics", "pydrake.systems.framework",
                  "pydrake.systems.analysis", "pydrake.systems.primitives", "sgi_drake.jit")


_HEAVY_IMPORTS = {"gfo": ("pydrake.solvers", "sgi_drake.jit"), "object": ("sgi_drake.jit", "trimesh")}


def _on_sigterm(signum, frame):
    if _SIGNALS["deferring"]:
        _SIGNALS["pending"] = signum
        return
    if _in_native_callback(frame):
        # Delivered again a moment later, when the callback has returned to C and C to Python.
        import os
        import threading

        threading.Timer(0.005, os.kill, (os.getpid(), signum)).start()
        return
    raise KeyboardInterrupt


def _in_native_callback(frame) -> bool:
    """Whether llvmlite's Python code is on the stack: the object-cache callbacks that C calls
    while numba loads or compiles a kernel. A KeyboardInterrupt raised there is "ignored" by
    ctypes, and the C side then crashed the interpreter (measured: exit −11 from a SIGTERM
    1.5 s into `run`)."""
    while frame is not None:
        if "llvmlite" in frame.f_code.co_filename:
            return True
        frame = frame.f_back
    return False


def _load_heavy_modules(command: str) -> None:
    """Import what ``command`` needs with signals deferred; a signal that came meanwhile
    is raised (as KeyboardInterrupt) once the imports are complete."""
    import importlib

    _SIGNALS["deferring"] = True
    try:
        for name in _HEAVY_IMPORTS.get(command, _DRAKE_MODULES):
            importlib.import_module(name)
    finally:
        _SIGNALS["deferring"] = False
    if _SIGNALS["pending"] is not None:
        raise KeyboardInterrupt


def _check_mode(scenario, mode: str) -> None:
    from ..sgi import PAPER_TORQUE_LIMITS

    if mode == "paper" and scenario.torque_limits:
        raise InputError(f"--mode paper: {scenario.source}: {PAPER_TORQUE_LIMITS}")


def _command(sub, name: str, help: str, description: str | None = None):
    """A sub-command whose --help ends with the exit codes."""
    return sub.add_parser(name, help=help, description=description or help, epilog=EPILOG,
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def _check_max_iterations(value) -> None:
    if value is not None and value < 1:
        raise InputError("--max-iterations: must be >= 1")


def _is_grasp_error(err: Exception) -> bool:
    """An infeasible GFO or a failed IK at a scenario's own grasp (bad input, exit 2)."""
    evaluation = sys.modules.get("sgi_drake.evaluation")
    kinematics = sys.modules.get("sgi_drake.hands.kinematics")
    return ((evaluation is not None and isinstance(err, evaluation.GfoInfeasibleError))
            or (kinematics is not None and isinstance(err, kinematics.IkError)))


def _negative_values(argv: list[str]) -> list[str]:
    """``--p -0.5,…`` as ``--p=-0.5,…``: argparse takes a value that starts with "-" and is
    not a plain number for an option."""
    out = []
    i = 0
    while i < len(argv):
        if argv[i] == "--p" and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"--p={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out
