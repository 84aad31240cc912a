"""The assumption sensitivity study (`hydroarm-experiments --suite sensitivity`, issue 13).

The plant's values are assumed (masses, valve sizes, friction, leakage, fluid, pump; the paper
gives none of them). The study makes the Section 4 runs of both protocols, with their ablations,
on perturbed plants (config/experiments/suites/sensitivity.yaml: each assumed value at -20 %
and +20 % one at a time, then plants with every value drawn in +-20 %, sensor noise on in all),
through the in-process lock-step runner, and evaluates the protocols' own paper claims with
their own margins (`checks.claim_checks`) on each plant: how often does each claim hold?

The controller keeps the shipped config on every plant: only the simulated arm changes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from hydroarm_control.bags.analysis import RunData
from hydroarm_control.experiments.analysis import run_metrics
from hydroarm_control.experiments.checks import Check, claim_checks
from hydroarm_control.experiments.inprocess import InProcessRun
from hydroarm_control.experiments.metrics import RunMetrics
from hydroarm_control.experiments.pool import PoolRun, default_jobs, result_data, run_many
from hydroarm_control.experiments.protocol import Protocol, load_protocol
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import (
    LPM,
    MPA,
    HydroarmConfig,
    Section,
    config_dir,
    load_config,
    read_yaml,
)
from hydroarm_sim.config import SimConfig, load_sim_config

Scale = Callable[[SimConfig, HydroarmConfig, float], tuple[SimConfig, HydroarmConfig]]


def _times(values: tuple[float, ...], f: float) -> tuple[float, ...]:
    return tuple(v * f for v in values)


def _masses(sim: SimConfig, cfg: HydroarmConfig, f: float) -> tuple[SimConfig, HydroarmConfig]:
    d = cfg.dynamics
    return sim, replace(cfg, dynamics=replace(d, link_masses=_times(d.link_masses, f),
                                              payload=d.payload * f))


def _sim(section: str, field: str) -> Scale:
    def scale(sim: SimConfig, cfg: HydroarmConfig, f: float) -> tuple[SimConfig, HydroarmConfig]:
        sec = getattr(sim, section)
        value = getattr(sec, field)
        new = _times(value, f) if isinstance(value, tuple) else value * f
        return replace(sim, **{section: replace(sec, **{field: new})}), cfg
    return scale


def _leakage(sim: SimConfig, cfg: HydroarmConfig, f: float) -> tuple[SimConfig, HydroarmConfig]:
    c = sim.cylinders
    sim = replace(sim, cylinders=replace(c, internal_leakage=_times(c.internal_leakage, f),
                                         external_leakage=_times(c.external_leakage, f)))
    return replace(sim, valves=replace(sim.valves, null_leakage=sim.valves.null_leakage * f)), cfg


# The assumed values of the plant a study may perturb, by name (sensitivity.yaml `factors`).
FACTORS: Mapping[str, Scale] = {
    "link_masses": _masses,  # dynamics_assumed.link_masses_kg and payload (hydroarm.yaml)
    "valve_sizes": _sim("valves", "flow_coefficient"),  # valves.rated_flow_lpm
    "viscous_friction": _sim("friction", "viscous"),
    "coulomb_friction": _sim("friction", "coulomb"),
    "leakage": _leakage,  # cross-piston, external and valve null leakage
    "bulk_modulus": _sim("fluid", "bulk_modulus"),
    "pump_droop": _sim("supply", "pump_droop"),
    "spool_bandwidth": _sim("valves", "bandwidth"),
    "reflected_inertia": _sim("cylinders", "reflected_inertia"),
}


@dataclass(frozen=True)
class Plant:
    """One perturbed plant: a name and the factor of each perturbed value (1 = shipped)."""

    name: str
    factors: Mapping[str, float]
    seed: int

    def configs(self, sim: SimConfig, cfg: HydroarmConfig, noise: Mapping[str, float]
                ) -> tuple[SimConfig, HydroarmConfig]:
        for factor, f in self.factors.items():
            sim, cfg = FACTORS[factor](sim, cfg, f)
        s = sim.sensors
        sensors = replace(s, seed=self.seed,
                          noise_position=math.radians(noise.get("position_deg", 0.0)),
                          noise_velocity=math.radians(noise.get("velocity_deg_s", 0.0)),
                          noise_pressure=noise.get("pressure_mpa", 0.0) * MPA,
                          noise_flow=noise.get("flow_lpm", 0.0) * LPM)
        return replace(sim, sensors=sensors), cfg


@dataclass(frozen=True)
class Study:
    algorithm_start: float
    algorithm_end: float
    analysis_window: tuple[float, float]
    path_window: tuple[float, float]
    noise: Mapping[str, float]
    plants: tuple[Plant, ...]
    step: float
    source_file: str = ""


def parse_study(root: Section) -> Study:
    if root.integer("schema_version") != 1:
        raise root.error("schema_version", root.raw("schema_version"), "1")
    sec = root.section("study")
    step = sec.number("step", lo=0.0, lo_open=True, hi=0.9)
    names = [str(x) for x in sec.sequence("factors")]
    for n in names:
        if n not in FACTORS:
            raise sec.error("factors", n, f"one of {', '.join(FACTORS)}")
    seed = sec.integer("seed", 0)
    plants: list[Plant] = []
    for n in names:
        for sign, label in ((-1, "minus"), (1, "plus")):
            plants.append(Plant(f"{n}_{label}{round(100 * step)}", {n: 1.0 + sign * step},
                                seed + len(plants)))
    rng = np.random.default_rng(seed)
    for i in range(sec.integer("random_plants", 0, lo=0)):
        f = {n: float(1.0 + rng.uniform(-step, step)) for n in names}
        plants.append(Plant(f"random_{i + 1}", f, seed + len(plants)))
    noise_sec = sec.section("noise")
    noise = {k: noise_sec.number(k, lo=0.0) for k in noise_sec.data}
    lo, hi = sec.numbers("analysis_window_s", 2, lo=0.0)
    plo, phi = sec.numbers("path_window_s", 2, lo=0.0)
    return Study(sec.number("algorithm_start_s", lo=0.0), sec.number("algorithm_end_s", lo=0.0),
                 (lo, hi), (plo, phi), noise, tuple(plants), step, root.source)


def load_study(path: str | os.PathLike[str] | None = None) -> Study:
    p = Path(path) if path is not None else \
        config_dir() / "experiments" / "suites" / "sensitivity.yaml"
    return parse_study(read_yaml(p))


def study_protocols(study: Study) -> list[Protocol]:
    """Sections 4.2 and 4.3 with the study's shortened times (same claims, same margins)."""
    out = []
    for name in ("section_4_2", "section_4_3"):
        p = load_protocol(name)
        out.append(replace(p, algorithm_start=study.algorithm_start,
                           algorithm_end=study.algorithm_end, sim_end=study.algorithm_end,
                           analysis_window=study.analysis_window, path_window=study.path_window,
                           runs=tuple(r for r in p.runs if r.method != "optimal"
                                      and r.role != "unsaturated")))
    return out


def study_runs(study: Study, protocols: Sequence[Protocol]) -> list[PoolRun]:
    """Every run of every plant, keyed (plant, protocol, run)."""
    sim0 = load_sim_config()
    cfg0 = load_config()
    out = []
    for plant in study.plants:
        sim, plant_cfg = plant.configs(sim0, cfg0, study.noise)
        for p in protocols:
            for r in p.runs:
                run = InProcessRun(
                    duration_s=p.sim_end, method=r.method, q_max_lpm=p.run_q_max(r) / LPM,
                    q_f_lpm=p.q_f / LPM, supply_pressure_mpa=p.supply_pressure / MPA,
                    start_joints=p.start_joints, target_start_s=p.algorithm_start,
                    target_duration_s=p.algorithm_duration,
                    chain=_chain(r.parameters), plant_config=plant_cfg, sim_config=sim)
                out.append(PoolRun((plant.name, p.name, r.name), run, r.method,
                                   {"q_max": p.run_q_max(r), "q_f": p.q_f,
                                    "pressure": p.supply_pressure}))
    return out


def _chain(parameters: Mapping[str, float]):  # noqa: ANN202 (ChainParameters)
    from hydroarm_control.chain.composed import ChainParameters

    fields: dict[str, Any] = {k: float(v) for k, v in parameters.items()}
    return ChainParameters(pump_pace=False, **fields)  # the paper's methods (graph.py)


@dataclass(frozen=True)
class PlantResult:
    plant: Plant
    checks: tuple[Check, ...]
    metrics: Mapping[str, Mapping[str, RunMetrics]]  # protocol -> run -> metrics


def _analyse_plant(plant: Plant, protocols: Sequence[Protocol],
                   data: Mapping[tuple[str, ...], RunData]) -> PlantResult:
    model = ArmModel.from_config()
    ref = data[(plant.name, "section_4_2", "pseudo_inverse")]
    checks: list[Check] = []
    metrics: dict[str, dict[str, RunMetrics]] = {}
    for p in protocols:
        runs = {}
        for r in p.runs:
            m, _ = run_metrics(data[(plant.name, p.name, r.name)], ref, p, r, model, bound=False)
            runs[r.name] = m
        metrics[p.name] = runs
        checks += [c for c in claim_checks(p.name, p.claims, runs) if c.group == "paper"]
    return PlantResult(plant, tuple(checks), metrics)


def run_study(study: Study, *, jobs: int | None = None, progress: bool = True
              ) -> list[PlantResult]:
    protocols = study_protocols(study)
    items = study_runs(study, protocols)
    results = run_many(items, jobs=jobs, label="sensitivity study", progress=progress)
    data = {it.key: result_data(results[it.key], "/".join(it.key), it.method,
                                q_max=it.info["q_max"], q_f=it.info["q_f"],
                                supply_pressure=it.info["pressure"]) for it in items}
    todo = [(plant, protocols, {k: v for k, v in data.items() if k[0] == plant.name})
            for plant in study.plants]
    n = jobs if jobs is not None else default_jobs()
    if n <= 1:
        return [_analyse_plant(*t) for t in todo]
    with ProcessPoolExecutor(max_workers=n) as pool:
        return list(pool.map(_analyse_plant, *zip(*todo, strict=True)))


def nominal_checks(study: Study, *, jobs: int | None = None) -> list[Check]:
    """The same claims on the shipped plant with noise on (the study's zero point)."""
    nominal = replace(study, plants=(Plant("nominal", {}, 0),))
    return list(run_study(nominal, jobs=jobs, progress=False)[0].checks)


# ---- report ---------------------------------------------------------------------------------


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def study_section(study: Study, results: Sequence[PlantResult], command: str,
                  wall_time: float) -> str:
    """The report's sensitivity section: how often each claim holds, where it fails."""
    claims: dict[tuple[str, str], list[Check]] = {}
    for r in results:
        for c in r.checks:
            claims.setdefault((c.protocol, c.claim), []).append(c)
    rows = []
    for (proto, claim), cs in claims.items():
        eff = [c.effect for c in cs if math.isfinite(c.effect)]
        failed = [r.plant.name for r in results for c in r.checks
                  if (c.protocol, c.claim) == (proto, claim) and not c.passed]
        rows.append([proto, claim, f"{sum(c.passed for c in cs)}/{len(cs)}", cs[0].margin,
                     f"{min(eff):+.2f} / {float(np.median(eff)):+.2f} / {max(eff):+.2f}"
                     if eff else "n/a",
                     "every plant" if len(failed) == len(cs) and len(cs) > 1
                     else ", ".join(failed) if failed else "-"])
    n_runs = sum(len(m) for r in results for m in r.metrics.values())
    out = ["## Assumption sensitivity study", "",
           f"Generated by `{command}` ({len(results)} perturbed plants, {n_runs} in-process "
           f"runs in {wall_time:.0f} s wall time). Each assumed plant value at -/+"
           f"{round(100 * study.step)} % one at a time, then plants with every value drawn in "
           f"+-{round(100 * study.step)} %; sensor noise on in all ("
           + ", ".join(f"{k} {v:g}" for k, v in study.noise.items()) + "). The controller "
           "keeps the shipped config. The circle of both protocols, shortened: target from "
           f"{study.algorithm_start:g} s to {study.algorithm_end:g} s, metrics over "
           f"{study.analysis_window[0]:g}-{study.analysis_window[1]:g} s, paths over "
           f"{study.path_window[0]:g}-{study.path_window[1]:g} s. The claims and margins are "
           "the protocol files' own. Settings: `config/experiments/suites/sensitivity.yaml`.",
           "",
           _table(["protocol", "claim", "holds on", "pass margin",
                   "effect min / median / max", "fails on"], rows), "",
           _table(["plant", "factors"],
                  [[r.plant.name, ", ".join(f"{k} x{v:.3f}" for k, v in r.plant.factors.items())]
                   for r in results if r.plant.name.startswith("random")]), ""]
    return "\n".join(out)
