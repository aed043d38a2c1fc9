"""Readable text for results (the CLI table)."""

from __future__ import annotations

import numpy as np


def format_equilibrium(eq) -> str:
    lines = [
        f"converged              {eq.converged}  ({eq.iterations} Newton iterations, "
        f"{eq.factorizations} factorizations: {eq.message})",
        f"protrusion TP          {eq.protrusion_nm:10.4f} nm",
        f"flying height (trans.) {eq.fh_transducer_nm:10.4f} nm",
        f"minimum spacing d*     {eq.min_spacing_nm:10.4f} nm",
        f"h_te (TE centre)       {eq.h_te_nm:10.4f} nm",
        f"pitch                  {eq.pitch_urad:10.4f} urad",
        f"roll                   {eq.roll_urad:10.4f} urad",
        "forces (N):",
    ]
    lines += [f"  {k:<22s}{v: .6e}" for k, v in eq.forces.items()]
    lines.append("torques about the pivot (N m):")
    lines += [f"  {k:<22s}{v: .6e}" for k, v in eq.torques.items()]
    lines.append("stiffness K (N/m), rows F, T_pitch/L, T_roll/B; cols z, L*pitch, B*roll:")
    for row in np.atleast_2d(eq.stiffness):
        lines.append("  " + "  ".join(f"{v: .4e}" for v in row))
    eig = ", ".join(f"{e.real:.4e}" + (f"{e.imag:+.2e}j" if abs(e.imag) > 0 else "") for e in eq.eigenvalues)
    lines.append(f"eigenvalues            {eig}")
    lines.append(f"det K                  {eq.det_k:.4e}")
    lines.append(f"min eig of sym(K)      {eq.min_sym_eigenvalue:.4e}")
    lines.append(f"stable                 {eq.stable}")
    return "\n".join(lines)
