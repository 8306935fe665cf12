#!/usr/bin/env python3
"""Import structure of the radar_repr_ros package, read with ast (the package is never imported).

Prints the module import cycles, the subpackage import cycles, the private cross-module uses,
the lines per subpackage and the 10 longest functions.  The rules behind each count are in
radar_repr_ros/devtools/import_graph.py (the same analysis that test/test_architecture.py runs).

    python scripts/arch_report.py                 # this checkout
    python scripts/arch_report.py --root /tmp/co  # another checkout (e.g. a git worktree)
    python scripts/arch_report.py --json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _load_analysis():
    """Load import_graph.py by its path: no import of the radar_repr_ros package itself, and the
    analysis of this checkout can read a checkout (``--root``) that predates it."""
    path = REPO / "radar_repr_ros" / "devtools" / "import_graph.py"
    spec = importlib.util.spec_from_file_location("_arch_import_graph", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


def _print_text(r: dict) -> None:
    print(f"root: {r['root']}  ({r['modules']} modules, {r['import_edges']} import edges)")
    print(f"module import cycles: {len(r['module_cycles'])}")
    for c in r["module_cycles"]:
        print(f"  [{len(c['modules'])} modules] " + " -> ".join(c["example"]))
        for e in c["edges"]:
            print(f"      {e}")
    print(f"subpackage import cycles: {len(r['subpackage_cycles'])}")
    for c in r["subpackage_cycles"]:
        print(f"  [{len(c['subpackages'])} subpackages] " + " -> ".join(c["example"]))
        for e in c["edges"]:
            print(f"      {e}")
    print(f"private cross-module uses: {len(r['private_uses'])}")
    for u in r["private_uses"]:
        print(f"  {u}")
    print(f"lines per subpackage (total {r['total_lines']}):")
    for name, n in r["lines_per_subpackage"].items():
        print(f"  {n:6d}  {name}")
    print("10 longest functions:")
    for f in r["longest_functions"]:
        print(f"  {f['lines']:5d}  {f['name']}  ({f['where']})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=REPO, help="checkout to analyse")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = parser.parse_args(argv)
    graph = _load_analysis()
    if not (args.root / graph.PACKAGE).is_dir():
        parser.error(f"{args.root} has no {graph.PACKAGE}/ folder")
    r = graph.report(graph.scan(args.root))
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        _print_text(r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
