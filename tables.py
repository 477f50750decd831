"""Render a sweep's tables: ``python tables.py SWEEP_DIR [--sweep NAME]``.

Reads the job folders of a finished or partly finished sweep (``train.py --multirun sweep=NAME``)
and writes ``table.md`` and ``table.tex`` into SWEEP_DIR in the paper's layout, then prints the
markdown. The sweep's name is read from its multirun.yaml unless --sweep gives it; the layout is
the ``table`` node of ``sweeps/<name>.yaml``.
"""
import argparse
import sys

from htmnet.sweeps.layout import sweep_names
from htmnet.sweeps.tables import render_markdown, write_tables


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", help="the sweep folder (holds multirun.yaml and one folder per job)")
    parser.add_argument("--sweep", choices=sweep_names(), help="table layout (default: detected from the folder)")
    args = parser.parse_args(argv)
    try:
        table, paths = write_tables(args.sweep_dir, args.sweep)
    except (FileNotFoundError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(render_markdown(table))
    print(f"written: {paths['markdown']} and {paths['latex']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
