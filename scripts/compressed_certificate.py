"""The L2 bound that the compressed s-loop of the improved law keeps (issue 12).

    python scripts/compressed_certificate.py --out out/certificate [--quick]

The improved law uses u_r = -(D^T D)^-1 B2^T P (I + c X)^-1 s, X = B2 (D^T D)^-1 B2^T P,
instead of (10). With the same storage s^T P s, the dissipation inequality of (16) is
checked at the design's 10,000 sampled states and the box corners
(`design.period.compressed_hji_worst`); the smallest gamma for which it holds is found by
bisection, for the paper's design and the improved law's (1 kHz), without and with the
compression, with z weighted by the design's own h, by the paper's h = 10 and by h = 1:
an L2 bound by sampling, not a vertex certificate. Writes OUT/certificate.json.
--quick: 20 bisection steps.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fjr_drake.studies.improved import certificate_rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/certificate", help="output directory")
    parser.add_argument("--quick", action="store_true", help="20 bisection steps")
    args = parser.parse_args(argv)
    rows = certificate_rows(bisections=20 if args.quick else 60)
    print(
        "| design and law | certified gamma | smallest gamma at the sampled states: own z "
        "| paper's z (h = 10) | h = 1 |"
    )
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['design']} | {r['certified_gamma']:g} | {r['gamma_own_z']:.4g} "
            f"| {r['gamma_paper_z']:.4g} | {r['gamma_h1']:.4g} |"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "certificate.json").write_text(json.dumps(rows, indent=2, allow_nan=True))
    print(f"wrote {out / 'certificate.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
