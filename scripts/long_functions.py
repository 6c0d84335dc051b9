#!/usr/bin/env python3
"""Lists the functions of problems/ and solvers/ longer than a limit (default 120 lines).

A function starts at a line in column 0 that opens a parameter list, its body at the first line
after it that ends with '{', and it ends at the next '}' in column 0 (clang-format's layout).
Usage: long_functions.py [LIMIT] [DIR...]"""
import os
import re
import sys

limit = int(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1].isdigit() else 120
dirs = [a for a in sys.argv[1:] if not a.isdigit()] or ["problems", "solvers"]
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
head = re.compile(r"^(?!namespace|struct|class|enum|union|extern|#|//|template)[A-Za-z_].*\(")
found = []
for d in dirs:
    for base, _, files in os.walk(os.path.join(root, d)):
        for f in sorted(files):
            if not f.endswith((".cpp", ".hpp")):
                continue
            path = os.path.join(base, f)
            lines = open(path, encoding="utf-8").read().split("\n")
            i = 0
            while i < len(lines):
                if head.match(lines[i]):
                    j = i
                    while j < len(lines) and not lines[j].rstrip().endswith(("{", ";")):
                        j += 1
                    if j < len(lines) and lines[j].rstrip().endswith("{") and \
                            not lines[j].rstrip().endswith("} {"):
                        k = j + 1
                        while k < len(lines) and not lines[k].startswith("}"):
                            k += 1
                        if k - i + 1 > limit:
                            found.append((k - i + 1, os.path.relpath(path, root), i + 1,
                                          lines[i].split("(")[0]))
                        i = k
                i += 1
for n, path, line, name in sorted(found, reverse=True):
    print(f"{n:5d} lines  {path}:{line}  {name}")
