#!/usr/bin/env python3
"""Lists the longest functions of the tree and fails when one is over its limit.

A function should read as the steps it takes: at most 80 lines in src/ (the
library and the CLI), 120 in bench/ and python/ (harnesses and bindings, whose
tables of options run longer). Lengths come from universal-ctags (Debian's
universal-ctags), from a function's first line to its closing brace.

    scripts/function_lengths.py            check, and list the ten longest
    scripts/function_lengths.py --top 40   list more
"""
import argparse
import json
import pathlib
import subprocess
import sys

LIMITS = {"src": 80, "bench": 120, "python": 120}


def function_lengths(root, folder):
    out = subprocess.run(
        ["ctags", "--languages=C++,Python", "--kinds-C++=f", "--kinds-Python=f", "--fields=+ne",
         "--output-format=json", "-R", "-o", "-", folder],
        cwd=root, check=True, capture_output=True, text=True).stdout
    rows = []
    for line in out.splitlines():
        tag = json.loads(line)
        if tag.get("_type") == "tag" and "end" in tag:
            rows.append((tag["end"] - tag["line"] + 1, f'{tag["path"]}:{tag["line"]}', tag["name"]))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=10, help="how many of the longest to list")
    args = parser.parse_args()
    root = pathlib.Path(__file__).resolve().parent.parent
    over = []
    everything = []
    for folder, limit in LIMITS.items():
        rows = function_lengths(root, folder)
        everything += rows
        over += [(n, where, name, limit) for n, where, name in rows if n > limit]
    everything.sort(reverse=True)
    for n, where, name in everything[:args.top]:
        print(f"{n:5d}  {where}  {name}")
    for n, where, name, limit in sorted(over, reverse=True):
        print(f"over the limit: {where} {name} is {n} lines (at most {limit})", file=sys.stderr)
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
