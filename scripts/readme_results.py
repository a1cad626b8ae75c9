"""Copy the pipeline's headline tables into the README (`make results`).

    .venv/bin/python scripts/readme_results.py --summary results/summary.md --readme README.md \
        [--crossval runs/crossval/crossval.md]

`make demo`'s report stage writes `results/summary.md` (`handover-ml report
--summary-md`) from the metrics DVC tracks; this replaces the README's text between
`<!-- results:begin -->` and `<!-- results:end -->` with it. `--crossval` does the same
between `<!-- crossval:begin -->` and `<!-- crossval:end -->` with the table of
`scripts/crossval.py` (its OUT/crossval.md).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from handover_core.errors import HandoverError
from handover_ml.report import splice_results

log = logging.getLogger("readme_results")


def arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--summary", type=Path, default=Path("results/summary.md"))
    ap.add_argument("--readme", type=Path, default=Path("README.md"))
    ap.add_argument("--crossval", type=Path, default=None, help="scripts/crossval.py's table")
    return ap


def main() -> int:
    args = arg_parser().parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    blocks = [("results", args.summary, "run `make demo` first")]
    if args.crossval is not None:
        blocks.append(("crossval", args.crossval, "run scripts/crossval.py first"))
    try:
        readme = args.readme.read_text()
    except OSError as err:
        log.error("%s: %s", args.readme, err.strerror)
        return 2
    for name, path, hint in blocks:
        try:
            text = path.read_text()
        except OSError as err:
            log.error("%s: %s (%s)", path, err.strerror, hint)
            return 2
        try:
            readme = splice_results(readme, text, name)
        except HandoverError as err:
            log.error("%s", err)
            return 2
        log.info("%s: %s from %s", args.readme, name, path)
    args.readme.write_text(readme)
    return 0


if __name__ == "__main__":
    sys.exit(main())
