"""Shared fixtures: the default preset and the closed loops that several test files read.

The UDDS runs cost about half a second each, so they are computed once per
session.
"""

from __future__ import annotations

import pytest

from nonlinear_ref import amini2018
from qpbtm import NoCooling, RuleBased, load_cycle, simulate


@pytest.fixture(scope="session")
def preset():
    """The default ``amini2018`` parameters."""
    return amini2018()


@pytest.fixture(scope="session")
def udds():
    """The shipped UDDS cycle."""
    return load_cycle("udds")


@pytest.fixture(scope="session")
def udds_uncooled():
    """UDDS from 35 degC and SOC 0.8 with the cooler off."""
    return simulate("udds", NoCooling(), t0_C=35.0)


@pytest.fixture(scope="session")
def udds_rule_based():
    """UDDS from 35 degC and SOC 0.8 with the on/off thermostat."""
    return simulate("udds", RuleBased(), t0_C=35.0)


@pytest.fixture(scope="session")
def us06_rule_based():
    """US06 from 35 degC and SOC 0.8 with the on/off thermostat (demand beyond the pack)."""
    return simulate("us06", RuleBased(), t0_C=35.0)
