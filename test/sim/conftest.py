"""Fixtures of the plant tests: one compiled plant per session, reset by every test."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hydroarm_control.model import ArmModel
from hydroarm_sim.config import load_sim_config
from hydroarm_sim.plant import HydraulicArmPlant

DT = 0.01  # the paper's control period [s]


@pytest.fixture(scope="session")
def sim_config():
    return load_sim_config()


@pytest.fixture(scope="session")
def shared_plant():
    return HydraulicArmPlant.from_config()


@pytest.fixture()
def plant(shared_plant):
    """The shipped plant at the start joints, supply settings back to the config's."""
    cfg = shared_plant.model.config.hydraulics
    shared_plant.set_supply(q_max=cfg.q_max, pressure=cfg.supply_pressure)
    shared_plant.reset()
    return shared_plant


def make_plant(sim_config, **changes):
    """A plant whose sim config sections are replaced: make_plant(cfg, cylinders={...})."""
    sim = sim_config
    for section, fields in changes.items():
        sim = replace(sim, **{section: replace(getattr(sim, section), **fields)})
    return HydraulicArmPlant(ArmModel.from_config(), sim)


def run(plant, commands, dt=DT):
    """Step the plant through a sequence of commands; returns the states after each step."""
    return [plant.step(np.asarray(c, dtype=float), dt) for c in commands]
