"""gdc_theory: numerical checks of the theory behind Geodesic Duality Control.

Each module turns one group of the source's claims into statements that a
computer can check, and reports what holds and what does not, with a witness.
"""

from __future__ import annotations

__all__: list[str] = []
