"""Calibration of the one unknown plant parameter, the resistance scale k.

No source gives the paper's pack resistance. It is fixed from the plant's
own behaviour, never from a controller result: with no cooling, one UDDS from
35 degC and SOC 0.8 must heat the pack by 10 K, which puts the uncooled peak
at 45 degC, above the 40 degC limit the paper's Fig. 2 shows being violated.
The rise is monotone in k, so a bracketing root finder gives k uniquely.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import brentq

from .params import Preset
from .plant import BatteryPlant
from .vehicle import traction_power_W


def uncooled_rise_K(preset: Preset, speed_mps, t0_C: float = 35.0, soc0: float = 0.8) -> float:
    """Temperature rise over a 1 Hz speed profile with the cooler off."""
    plant = BatteryPlant(preset)
    temp, soc = t0_C, soc0
    for p_trac in traction_power_W(preset.vehicle, speed_mps):
        step = plant.step(temp, soc, float(p_trac), 0.0)
        temp, soc = step.temp_C, step.soc
    return temp - t0_C


def calibrate_r_scale(
    preset: Preset,
    speed_mps,
    target_rise_K: float = 10.0,
    t0_C: float = 35.0,
    soc0: float = 0.8,
    bracket: tuple[float, float] = (0.5, 20.0),
    xtol: float = 1e-4,
) -> float:
    """Resistance scale k at which the uncooled rise equals ``target_rise_K``."""
    speed = np.asarray(speed_mps, dtype=float)

    def excess(k: float) -> float:
        battery = dataclasses.replace(preset.battery, r_scale=k)
        return uncooled_rise_K(preset.replace(battery=battery), speed, t0_C, soc0) - target_rise_K

    return float(brentq(excess, *bracket, xtol=xtol))
