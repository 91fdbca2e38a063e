"""Renders the station's block diagram from Drake's ``GetGraphvizString()``: ``python -m diagrams.render_graphviz OUT``.

``OUT`` ending in ``.svg``/``.png`` is rendered with Graphviz's ``dot`` (Debian package ``graphviz``); ``.dot``
writes the source.  ``make diagram`` regenerates ``docs/station.svg``.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
from pathlib import Path

from diagrams.station import StationConfig, make_station


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--max-depth", type=int, default=1)
    args = p.parse_args(argv)
    dot = make_station(StationConfig()).GetGraphvizString(max_depth=args.max_depth)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.out.suffix == ".dot":
        args.out.write_text(dot)
        return
    if shutil.which("dot") is None:
        raise SystemExit("Graphviz 'dot' not found: apt-get install -y graphviz (or write a .dot file)")
    subprocess.run(["dot", f"-T{args.out.suffix[1:]}", "-o", str(args.out)], input=dot.encode(), check=True)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
