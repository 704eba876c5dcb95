"""How the shipped meniscus–cartilage law was chosen: a scan of eq 2-3's k at the cartilage law's exponent.

Thesis §2.2.3 fitted k_m, e_m to one FE z-displacement curve (Table 3.2: 19 N/mm^e, 3.37). With a sound chain and
seated menisci that law leaves the menisci ~12 % of an 800 N compression at full extension, where intact menisci
carry about half (Walker & Erkman 1975; Shrive et al. 1978; Seedhom & Hargreaves 1979; Ahmed & Burke 1983), the
lateral at least as much as the medial. This scan runs the compression (with and without menisci) for Table 3.2's
law and for k ∈ {100, 327, 1000} N/mm^e at e = 2.07 (the cartilage law's exponent, Table 3.2) and prints the
menisci's share of the axial load (total, medial, lateral; and of each compartment's load) and the with − without
load-point z (thesis, from Table 3.2's RMS/NRMS: ≈ −0.33 mm). The shipped law ('calibrated-load-share') is the k
whose share falls in 40–70 % with lateral ≥ medial and whose z change is nearest the thesis's.

    .venv/bin/python benchmarks/meniscus_contact_scan.py [--spec KNEE.json] [--k 100 200 ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from schemas import CompressionSpec, KneeModelSpec
from sim.scenarios.compression import run

LAWS = [(19.0, 3.37), (100.0, 2.07), (327.0, 2.07), (1000.0, 2.07)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--spec", help="KneeModelSpec JSON (default: parametric knee)")
    parser.add_argument("--k", type=float, nargs="+", help="k values (N/mm^e) at e = 2.07 instead of the default laws")
    args = parser.parse_args()
    laws = [(k, 2.07) for k in args.k] if args.k else LAWS
    base = KneeModelSpec.model_validate_json(Path(args.spec).read_text()) if args.spec else KneeModelSpec()
    print("k N/mm^e   e     share %  medial  lateral | compartment med/lat % | dz mm   (thesis ≈ −0.33)")
    for k, e in laws:
        law = {"stiffness_N_per_mm_pow_e": k, "exponent": e, "damping_Ns_per_mm": 0.1}
        contact = base.contact.model_copy(update={"meniscus": base.contact.meniscus.model_validate(law)})
        spec = base.model_copy(update={"contact": contact})
        metrics = run(spec, CompressionSpec(menisci="both")).metrics()
        w = metrics["variants"]["with_menisci"]
        share = w["meniscus_axial_load_share_at_peak_pct"]
        axial = w["meniscus_axial_load_at_peak_N"]
        med = 100 * axial["medial"] / (axial["medial"] + w["tibiofemoral_contact_force_medial_at_peak_N"])
        lat = 100 * axial["lateral"] / (axial["lateral"] + w["tibiofemoral_contact_force_lateral_at_peak_N"])
        dz = metrics["menisci_effect"]["z_displacement_change_at_peak_mm"]
        print(
            f"{k:9.1f} {e:5.2f}  {share['total']:7.1f} {share['medial']:7.1f} {share['lateral']:8.1f} | "
            f"{med:10.1f} / {lat:5.1f}      | {dz:+.3f}"
        )


if __name__ == "__main__":
    main()
