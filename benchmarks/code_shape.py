"""Code shape of cli/ and pipeline/: the largest modules and the functions over 60 lines.

    python benchmarks/code_shape.py [ROOT]
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    files = [p for d in ("cli", "pipeline") for p in (root / d).rglob("*.py")]
    sizes = sorted(((len(p.read_text().splitlines()), str(p.relative_to(root)))
                    for p in files), reverse=True)
    print("largest modules:", sizes[:3])
    long = []
    for p in files:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > 60:
                    long.append((n, f"{p.relative_to(root)}:{node.name}"))
    print("functions over 60 lines:", len(long), sorted(long, reverse=True))


if __name__ == "__main__":
    main()
