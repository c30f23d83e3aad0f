"""Magic Formula longitudinal tire model (pure numpy, no I/O): the plant's tires, and the
curve family the road's grip is read against (core.friction).

    F = Fz * D * sin(C * atan(B*s - E*(B*s - atan(B*s))))

with the longitudinal slip ``s`` signed as ``(r*omega - v) / max(|v|, |r*omega|)``: braking slip and
braking force are negative. The presets are the commonly quoted Pacejka "simplified" coefficient
sets for a passenger-car tire (peak friction D, stiffness factor B, shape C, curvature E).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MagicFormula:
    """Coefficients of the simplified Magic Formula; ``D`` is the peak friction coefficient."""

    B: float
    C: float
    D: float
    E: float

    def mu(self, slip: np.ndarray | float) -> np.ndarray | float:
        """Friction coefficient F/Fz at longitudinal slip ``slip``."""
        bs = self.B * np.asarray(slip)
        return self.D * np.sin(self.C * np.arctan(bs - self.E * (bs - np.arctan(bs))))

    @property
    def slip_stiffness(self) -> float:
        """dmu/ds at zero slip (B*C*D); times Fz it is the tire's slip stiffness C_kappa in N."""
        return self.B * self.C * self.D


# Surface presets: typical Pacejka coefficient sets for dry asphalt, wet asphalt, snow and ice.
SURFACES: dict[str, MagicFormula] = {
    "dry": MagicFormula(B=10.0, C=1.9, D=1.0, E=0.97),
    "wet": MagicFormula(B=12.0, C=2.3, D=0.82, E=1.0),
    "snow": MagicFormula(B=5.0, C=2.0, D=0.3, E=1.0),
    "ice": MagicFormula(B=4.0, C=2.0, D=0.1, E=1.0),
}


def magic_formula(
    slip: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, E: np.ndarray
) -> np.ndarray:
    """Vectorised friction coefficient for per-wheel coefficient arrays."""
    bs = B * slip
    return D * np.sin(C * np.arctan(bs - E * (bs - np.arctan(bs))))


def peak_slip(tire: MagicFormula, braking: bool = True) -> float:
    """Slip at the friction peak, found on a fine grid (used by docs and tests)."""
    s = np.linspace(0.0, -1.0 if braking else 1.0, 20001)
    return float(s[np.argmax(np.abs(tire.mu(s)))])
