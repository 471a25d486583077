"""Screenshot of a static inspection page in headless Chromium (what docs/*_inspect.png are).

    python scripts/inspect_screenshot.py PAGE.html OUT.png [--size 1200x900]

The page comes from ``python -m manipcal inspect DIR --html PAGE.html`` or
``scripts/inspect_base.py SESSION JSON --html PAGE.html``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from manipcal.viz.arm import ViewerMissing, screenshot_html


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("page", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--size", default="1200x900", help="window WIDTHxHEIGHT [px]")
    a = ap.parse_args(argv)
    try:
        w, h = (int(v) for v in a.size.lower().split("x"))
        screenshot_html(a.page, a.png, (w, h))
    except ValueError:
        print(f"error: --size: expected WIDTHxHEIGHT, got {a.size!r}", file=sys.stderr)
        return 2
    except (ViewerMissing, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {a.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
