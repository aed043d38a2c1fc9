"""Readable text for the command line: the equilibrium table, and the one-line errors of
the commands (``python -m physics``, ``python -m surrogate``, ``train.py``)."""

from __future__ import annotations

import sys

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


def cli_error(exc: BaseException) -> int:
    """The one line (``error: ...`` on stderr) and exit status 2 of an expected error of a
    command: bad input (ValueError) or a file that cannot be read or written (OSError)."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        text = f"{exc.filename}: {exc.strerror}"
    else:
        text = str(exc).strip().replace("\n", " ") or type(exc).__name__
    print(f"error: {text}", file=sys.stderr)
    return 2


def run_command(func, args) -> int:
    """``func(args)``, with an expected error (:func:`cli_error`) as its one line and exit
    status 2, and Ctrl-C as "interrupted" and status 130."""
    try:
        return func(args)
    except (ValueError, OSError) as exc:  # bad input, a file refused or not found
        return cli_error(exc)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
