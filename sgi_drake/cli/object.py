"""`sgi-drake object OBJECT`: what sgi-drake makes of an object."""

from __future__ import annotations

import json

from .common import (
    EXIT_OK,
    InputError,
    _command,
)


def cmd_object(args) -> int:
    import time

    from ..objects.overview import object_overview, overview_lines, overview_png
    from ..report import SCHEMA_VERSION, atomic_write, check_writable_file
    from ..scenario import ScenarioError, load_object_file

    if args.png is not None:
        check_writable_file(args.png, "--png")
    try:
        t = time.perf_counter()
        spec, _, _ = load_object_file(args.object)  # builds the object
        data = object_overview(spec, time.perf_counter() - t)
    except (ScenarioError, ValueError) as err:
        raise InputError(str(err)) from None
    if args.png is not None:
        atomic_write(args.png, overview_png(spec))
    if args.json:
        print(json.dumps({"schema_version": SCHEMA_VERSION, **data}, indent=1))
    else:
        print("\n".join(overview_lines(spec, data)))
        if args.png is not None:
            print(f"wrote {args.png}")
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    obj = _command(sub, "object", "what sgi-drake makes of an object: size, how its mesh was read, mass "
                   "properties, convex pieces",
                   "Build the object of OBJECT (a YAML with an object: block, or a scenario) as every "
                   "command does and say what came of it: its extents; for a mesh, how the file was read "
                   "(closed, merged by position, repaired, or open, and what was done), its volume against "
                   "its convex hull and its convex pieces; the mass properties and where they came from. "
                   "--json prints the same as one JSON object.")
    obj.add_argument("object", metavar="OBJECT")
    obj.add_argument("--png", metavar="FILE", help="also draw the surface and the convex pieces into FILE")
    obj.add_argument("--json", action="store_true", help="print JSON instead of lines")
    obj.set_defaults(func=cmd_object)

