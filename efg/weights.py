"""MLS weight functions of the normalised distance r = |x - x_I| / r_I.

Each weight is returned together with its gradient with respect to the evaluation
point x, written without the 1/r factor so that it stays finite at r = 0.
"""

from __future__ import annotations

import numpy as np

WEIGHTS = ("quartic", "cubic")


def quartic(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quartic spline and its derivative.

    .. math:: w(r) = 1 - 6r^2 + 8r^3 - 3r^4 = (1 - r)^3 (1 + 3r), \\quad r \\le 1

    and 0 beyond;  :math:`w'(r) = -12\\, r (1 - r)^2`.

    Returns
    -------
    w : w(r).
    g : w'(r) / r = -12 (1 - r)^2, so that
        :math:`\\nabla_x w = g \\,(x - x_I) / r_I^2`.
    """
    s = np.clip(1.0 - r, 0.0, None)  # 0 outside the support
    s2 = s * s
    return s2 * s * (1.0 + 3.0 * r), -12.0 * s2


def cubic(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic spline and its derivative divided by r.

    .. math::
        w(r) = \\begin{cases} 2/3 - 4r^2 + 4r^3 & r \\le 1/2 \\\\
                              4/3 - 4r + 4r^2 - 4r^3/3 & 1/2 < r \\le 1 \\\\
                              0 & r > 1 \\end{cases}

    Returns ``(w, w'(r)/r)``; :math:`w'/r = -8 + 12r` and :math:`-4(1 - r)^2 / r`.
    """
    s = np.clip(1.0 - r, 0.0, None)
    inner = r <= 0.5
    w = np.where(inner, 2.0 / 3.0 - 4.0 * r**2 + 4.0 * r**3, 4.0 / 3.0 * s**3)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(inner, -8.0 + 12.0 * r, -4.0 * s**2 / np.where(inner, 1.0, r))
    return w, g


def weight_function(name: str):
    """The weight function called ``name`` (one of :data:`WEIGHTS`)."""
    try:
        return {"quartic": quartic, "cubic": cubic}[name]
    except KeyError:
        raise ValueError(f"EFG weight {name!r} is not known; use one of {WEIGHTS}") from None
