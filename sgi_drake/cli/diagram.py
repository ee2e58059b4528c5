"""`sgi-drake diagram`: the Diagram's Graphviz picture."""

from __future__ import annotations

from .common import (
    EXIT_OK,
    _command,
    _load_scenario,
)


def cmd_diagram(args) -> int:
    import shutil
    import subprocess
    from pathlib import Path

    from ..report import atomic_write, check_writable_file
    from ..resources import diagrams_dir
    from ..systems import build_sgi_diagram

    scenario = _load_scenario(args.scenario or str(diagrams_dir() / "cylinder.yaml"))
    out = Path(args.out)
    check_writable_file(out.with_suffix(".svg"), "--out")
    diagram, _, _ = build_sgi_diagram(scenario, max_iterations=1)
    dot = diagram.GetGraphvizString(max_depth=1)
    if shutil.which("dot"):
        svg = subprocess.run(["dot", "-Tsvg"], input=dot.encode(), capture_output=True, check=True).stdout
        atomic_write(out.with_suffix(".svg"), svg)
        print(f"wrote {out.with_suffix('.svg')}")
    else:
        atomic_write(out.with_suffix(".dot"), dot)
        print(f"wrote {out.with_suffix('.dot')} (install Graphviz for an SVG)")
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    dia = _command(sub, "diagram", "write the Diagram's Graphviz picture (SVG, or .dot without Graphviz)")
    dia.add_argument("scenario", metavar="SCENARIO", nargs="?", default=None,
                     help="default: the shipped cylinder scenario")
    dia.add_argument("--out", default="diagrams/sgi_diagram", help="output path without extension")
    dia.set_defaults(func=cmd_diagram)

