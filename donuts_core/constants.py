"""Hardware facts of a DONUT shared by the kinematic and the physical side (paper section 3).

One definition each; everything that needs them imports them from here.
"""

from __future__ import annotations

import math

#: Connectors (SEPs, rigid zones) around one module (paper 3.1).
N_CONNECTORS: int = 12
#: Angle between neighbouring connectors, rad (30 deg); one move orbits the mover by this (paper Eq. 2).
CONNECTOR_PITCH_RAD: float = 2.0 * math.pi / N_CONNECTORS

#: One capacitor-bank charge of an SEP: charged over 75 ms, then discharged (paper 3.1), s.
PULSE_S: float = 0.075
#: Charges that flip an SEP's polarity from full opposite (paper 3.1, Fig. 3B: about five).
CHARGES_TO_FLIP: int = 5
#: Charges that turn an SEP off (paper 3.1: one pulse of lower current).
CHARGES_TO_OFF: int = 1
#: The capacitor bank: 1 mF (paper 3.1), F.
CAPACITANCE_F: float = 1e-3
#: The bank's voltage, boosted from the 3.7 V cell (paper 3.1), V.
BANK_VOLTAGE_V: float = 26.0
#: Energy of one charge, 0.5 C V^2 (paper 3.7), J.
ENERGY_PER_CHARGE_J: float = 0.5 * CAPACITANCE_F * BANK_VOLTAGE_V**2
#: Charges one battery pays for (paper 3.7: E_batt / (0.5 C V^2), about 6000).
BATTERY_CHARGES: int = 6000

#: Standard gravity, m/s^2.
GRAVITY_M_PER_S2: float = 9.81
