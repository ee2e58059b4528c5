"""`sgi-drake init OBJECT --out SCENARIO|DIR`: a grasp to start from."""

from __future__ import annotations

import sys

from .common import (
    EXIT_INFEASIBLE,
    EXIT_OK,
    InputError,
    _command,
)


def cmd_init(args) -> int:
    import math
    import os
    from pathlib import Path

    import yaml

    from .. import __version__
    from ..grasp_search import find_initial_grasps
    from ..hands import HandError, load_hand
    from ..report import atomic_write, check_writable_file
    from ..scenario import ScenarioError, load_object_file, load_scenario

    if args.seed < 0:
        raise InputError(f"--seed: must be >= 0, got {args.seed}")
    if not 1 <= args.attempts <= 100_000:
        raise InputError(f"--attempts: must be between 1 and 100000, got {args.attempts}")
    if not (math.isfinite(args.time_limit) and 0 < args.time_limit <= 36000):
        raise InputError(f"--time-limit: must be in (0, 36000] s, got {args.time_limit}")
    if args.count is not None and not 1 <= args.count <= 10_000:
        raise InputError(f"--count: must be between 1 and 10000, got {args.count}")
    if not 1 <= args.workers <= 256:
        raise InputError(f"--workers: must be between 1 and 256, got {args.workers}")
    if not 0 <= args.gravity_directions <= 6:
        raise InputError(f"--gravity-directions: expected 0 to 6, got {args.gravity_directions}")
    count = args.count or 1
    out = Path(args.out)
    if args.count is None:
        check_writable_file(out, "--out")
        outputs = [out]
    else:  # --out is a folder: DIR/grasp_000.yaml, …
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {out}: with --count, --out is a folder (this is a file)")
        outputs = [out / f"grasp_{k:03d}.yaml" for k in range(count)]
        check_writable_file(outputs[0], "--out")
    try:
        spec, block, gravity = load_object_file(args.object)
    except ScenarioError as err:
        raise InputError(str(err)) from None
    if spec.has_file:  # the written scenario's file path is relative to it
        block["file"] = os.path.relpath(spec.path.resolve(), outputs[0].resolve().parent)
    fingers = [f.strip() for f in args.fingers.split(",")] if args.fingers else None
    try:
        hand = load_hand(args.hand)
        hand.select(fingers)
    except HandError as err:
        option = "--fingers" if str(err).startswith("fingers:") else "--hand"
        raise InputError(f"{option}: {err}") from None
    if fingers is not None and len(fingers) < 2:
        raise InputError("--fingers: a grasp needs at least 2 fingers")
    name = args.name or (out.stem if args.count is None else "grasp")
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    found, tally = find_initial_grasps(spec, block, args.seed, gravity, count=count, attempts=args.attempts,
                                       time_limit=args.time_limit, name=name, progress=progress,
                                       hand=args.hand, fingers=fingers, workers=args.workers,
                                       gravity_directions=args.gravity_directions)
    options = ((f" --hand {args.hand}" if args.hand else "")
               + (f" --fingers {args.fingers}" if fingers else "")
               + (f" --gravity-directions {args.gravity_directions}" if args.gravity_directions else "")
               + (f" --count {args.count}" if args.count else ""))
    for path, (grasp, data) in zip(outputs, found, strict=False):
        if os.path.isabs(data.get("hand", "")):  # a hand YAML: relative to the written scenario
            data["hand"] = os.path.relpath(data["hand"], path.resolve().parent)
        header = (f"# Found by `sgi-drake init {args.object} --seed {args.seed}{options}` "
                  f"(sgi-drake {__version__}):\n"
                  f"# attempt {grasp.attempt} of a seeded contact-first search ({grasp.wall_time_s:.1f} s): "
                  "every fingertip\n"
                  f"# on the surface on its pad, joints >= 0.1 rad inside their limits, clearance "
                  f"{grasp.clearance * 1e3:.2f} mm, GFO feasible (also at mu/1.25), the hold check "
                  "holds it.\n"
                  f"# At the initial grasp F = {grasp.F:.6g} N, 1/M = {grasp.inv_manipulability:.6g}, "
                  f"Q = {grasp.joint_limit_measure:.6g};\n"
                  "# the weights make each term of z equal to 1 there (w1 = 1/F0, w2 = M0, w3 = 1/Q0).\n")
        text = header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
        atomic_write(path, text)
        try:
            load_scenario(path)  # what `run` will read
        except ScenarioError as err:  # a bug, not bad input: say so and keep nothing
            path.unlink()
            raise RuntimeError(f"init wrote a scenario that does not load: {err}") from None
        print(f"{path}: grasp found at attempt {grasp.attempt} in {grasp.wall_time_s:.1f} s "
              f"(F = {grasp.F:.4g} N, clearance {grasp.clearance * 1e3:.2f} mm)")
    if len(found) < count:
        what = "no feasible grasp" if not found else f"{len(found)} of {count} distinct grasps only"
        print(f"sgi-drake init: {args.object}: {what} in {tally}", file=sys.stderr)
        return EXIT_INFEASIBLE
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    init = _command(sub, "init", "search a feasible pad grasp of an object (all the hand's fingers, or "
                    "--fingers) and write a complete scenario (exit 3 when none is found)")
    init.add_argument("object", metavar="OBJECT", help="YAML with an object: block, or a scenario whose "
                      "object (and gravity) is used")
    init.add_argument("--out", metavar="SCENARIO|DIR", required=True,
                      help="the scenario YAML to write (with --count: the folder for DIR/grasp_000.yaml, …)")
    init.add_argument("--seed", type=int, default=0, help="the search's seed (default 0): same seed, "
                      "same grasp")
    init.add_argument("--attempts", type=int, default=200,
                      help="rounds of the search to try (default 200; a round places the hand up to 48 "
                      "times)")
    init.add_argument("--count", type=int, default=None,
                      help="write N distinct grasps (some finger's contact 1 cm or more from every other "
                      "grasp's) as DIR/grasp_000.yaml, … (exit 3 when fewer are found; those are written)")
    init.add_argument("--workers", type=int, default=1,
                      help="processes to run rounds on (default 1); the grasps do not depend on it")
    init.add_argument("--time-limit", type=float, default=900.0, help="seconds (default 900)")
    init.add_argument("--name", help="the scenario's name (default: the --out file's stem)")
    init.add_argument("--hand", metavar="NAME|FILE", default=None,
                      help="a packaged hand (dlr_hit_ii, the default) or a hand description YAML")
    init.add_argument("--fingers", metavar="A,B,C", default=None,
                      help="the fingers to grasp with, comma-separated (default: all the hand's)")
    init.add_argument("--gravity-directions", type=int, default=0, metavar="N",
                      help="also ask that the contacts can hold the object against gravity along each of "
                      "the first N of +x, -x, +y, -y, +z, -z of O (the GFO, as `hold --gravity-directions "
                      "N` tests it; default 0: the object file's gravity only)")
    init.add_argument("--quiet", action="store_true")
    init.set_defaults(func=cmd_init)

