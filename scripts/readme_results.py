"""Copy the pipeline's headline tables into the README (`make results`).

    .venv/bin/python scripts/readme_results.py --summary results/summary.md --readme README.md

`make demo`'s report stage writes `results/summary.md` (`handover-ml report
--summary-md`) from the metrics DVC tracks; this replaces the README's text between
`<!-- results:begin -->` and `<!-- results:end -->` with it.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from handover_ml.errors import HandoverMLError
from handover_ml.report import splice_results

log = logging.getLogger("readme_results")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--summary", type=Path, default=Path("results/summary.md"))
    ap.add_argument("--readme", type=Path, default=Path("README.md"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        results = args.summary.read_text()
    except OSError as err:
        log.error("%s: %s (run `make demo` first)", args.summary, err.strerror)
        return 2
    try:
        args.readme.write_text(splice_results(args.readme.read_text(), results))
    except HandoverMLError as err:
        log.error("%s", err)
        return 2
    log.info("%s: results from %s", args.readme, args.summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
