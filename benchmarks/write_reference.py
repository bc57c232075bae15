"""Write the configuration reference into README.md.

Usage:  python benchmarks/write_reference.py [--readme README.md] [--check]

Replaces the text between ``<!-- config:start -->`` and ``<!-- config:end -->`` in the README
with :func:`jsph.config.reference_markdown` (every key of every section with its type,
default, allowed values and unit, generated from the fields of ``jsph/config.py``). With
``--check`` nothing is written and the exit code is 1 when the README's block is stale
(``tests/test_docs.py`` checks the same).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jsph.config import reference_markdown
from jsph.io import replace_marker_block

ROOT = Path(__file__).resolve().parents[1]


def replace_block(text: str, body: str) -> str:
    """``text`` with the config block's body replaced by ``body``."""
    try:
        return replace_marker_block(text, "config", body)
    except ValueError as err:
        raise SystemExit(f"README: {err}") from None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--check", action="store_true", help="only check that the block is current")
    args = ap.parse_args(argv)
    readme = Path(args.readme)
    text = readme.read_text()
    new = replace_block(text, reference_markdown())
    if args.check:
        if new != text:
            print(f"{readme}: the configuration reference is stale; run "
                  "python benchmarks/write_reference.py", file=sys.stderr)
            return 1
        return 0
    if new != text:
        readme.write_text(new)
    print(f"wrote the configuration reference into {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
