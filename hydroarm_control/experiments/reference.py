"""The paper's own figures for Section 4, as data, each with where it is stated.

Every number the report quotes from Cheng, Li, Ding, Xu (Actuators 10(1):11, 2021) lives here,
in the paper's units, with the section/figure it comes from, so the report never types one by hand.
`metric` names the quantity in hydroarm's terms (see `hydroarm_control.experiments.metrics`);
`run` is the run (method) of the protocol it belongs to.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperFigure:
    """One number of the paper: value in `unit`, for `run` of `protocol`, from `source`."""

    protocol: str  # section_4_2 or section_4_3
    run: str  # run name (the method name; "*" for a protocol-wide figure)
    metric: str  # metric key (RunMetrics field) or a descriptive key for derived figures
    value: float
    unit: str
    source: str  # section / figure / equation of the paper
    note: str = ""


S42 = "section_4_2"
S43 = "section_4_3"

PAPER_FIGURES: tuple[PaperFigure, ...] = (
    # ---- Section 4.2: no saturation (Q_max 26.5 L/min, 12 MPa) --------------------------------
    PaperFigure(S42, "pseudo_inverse", "mean_joint4_speed", 13.57, "deg/s",
                "Section 4.2, Figure 9", "average actual velocity of Joint 4, 10-40 s"),
    PaperFigure(S42, "flow_optimization", "mean_joint4_speed", 7.56, "deg/s",
                "Section 4.2, Figure 9"),
    PaperFigure(S42, "pseudo_inverse", "mean_joint5_speed", 7.84, "deg/s",
                "Section 4.2, Figure 9", "average actual velocity of Joint 5, 10-40 s"),
    PaperFigure(S42, "flow_optimization", "mean_joint5_speed", 15.29, "deg/s",
                "Section 4.2, Figure 9"),
    PaperFigure(S42, "pseudo_inverse", "mean_theoretical_flow", 12.654, "L/min",
                "Section 4.2, Figure 8, eq 18", "theoretical average joint flow (no Q_l)"),
    PaperFigure(S42, "flow_optimization", "mean_theoretical_flow", 11.120, "L/min",
                "Section 4.2, Figure 8, eq 18", "-12.12 %"),
    PaperFigure(S42, "pseudo_inverse", "mean_system_flow", 15.687, "L/min",
                "Section 4.2, Figure 10", "average system (pump outlet) flow, 10-40 s"),
    PaperFigure(S42, "flow_optimization", "mean_system_flow", 14.197, "L/min",
                "Section 4.2, Figure 10; abstract",
                "-9.50 % (the paper writes 9.85 %, which is its energy change, eq 38)"),
    PaperFigure(S42, "pseudo_inverse", "energy", 94.490, "kJ", "Section 4.2, eq 38",
                "10-40 s at 12 MPa"),
    PaperFigure(S42, "flow_optimization", "energy", 85.182, "kJ", "Section 4.2, eq 38",
                "average power -310.3 W (-9.85 %)"),
    PaperFigure(S42, "flow_optimization", "mean_power_change", -310.3, "W",
                "Section 4.2; abstract", "versus pseudo_inverse"),
    PaperFigure(S42, "flow_optimization", "max_flow_reduction", 9.27, "L/min",
                "Section 4.2, Figure 10", "largest instantaneous reduction, at t = 12.25 s"),
    # ---- Section 4.3: saturation (Q_max 17 L/min, Q_f 15 L/min) -------------------------------
    PaperFigure(S43, "pseudo_inverse", "unsaturated_peak_flow", 23.5, "L/min",
                "Section 4.3, Figure 12", "peak the pseudo-inverse would need without the cap"),
    PaperFigure(S43, "pseudo_inverse", "max_position_error", 91.61, "mm",
                "Section 4.3, Figure 14", "against the normal trajectory"),
    PaperFigure(S43, "pseudo_inverse", "max_direction_error", 28.97, "deg",
                "Section 4.3, Figure 14"),
    PaperFigure(S43, "pseudo_inverse", "mean_endpoint_speed", 308.05, "mm/s",
                "Section 4.3, Figure 13", "'the original value', 10-40 s"),
    PaperFigure(S43, "anti_saturation", "mean_endpoint_speed", 267.48, "mm/s",
                "Section 4.3, Figure 13"),
    PaperFigure(S43, "anti_saturation", "max_position_error", 90.51, "mm",
                "Section 4.3, Figure 14"),
    PaperFigure(S43, "anti_saturation", "mean_position_error", 42.83, "mm",
                "Section 4.3, Figure 14"),
    PaperFigure(S43, "anti_saturation_flow_optimization", "mean_endpoint_speed", 287.60, "mm/s",
                "Section 4.3, Figure 13; abstract", "+20.12 mm/s, +7.52 % over anti_saturation"),
    PaperFigure(S43, "anti_saturation_flow_optimization", "max_direction_error", 8.19, "deg",
                "Section 4.3, Figure 14; abstract", "-71.73 % versus pseudo_inverse"),
    PaperFigure(S43, "anti_saturation_flow_optimization", "max_position_error", 71.88, "mm",
                "Section 4.3, Figure 14", "-20.58 % versus anti_saturation"),
    PaperFigure(S43, "anti_saturation_flow_optimization", "mean_position_error", 24.59, "mm",
                "Section 4.3, Figure 14; abstract", "-42.59 % versus anti_saturation"),
    PaperFigure(S43, "anti_saturation", "cumulative_flow", 6677.3, "mL",
                "Section 4.3, eq 38"),
    PaperFigure(S43, "anti_saturation_flow_optimization", "cumulative_flow", 6386.9, "mL",
                "Section 4.3, eq 38"),
    PaperFigure(S43, "anti_saturation", "energy", 80.128, "kJ", "Section 4.3, eq 38"),
    PaperFigure(S43, "anti_saturation_flow_optimization", "energy", 76.643, "kJ",
                "Section 4.3, eq 38", "-4.37 %"),
    PaperFigure(S43, "anti_saturation_flow_optimization", "mean_compute_time", 3.0, "ms",
                "Section 4.3; abstract", "average time step, Intel Core i7 2.6 GHz, Simulink"),
)

# The percentages the paper states (abstract, Sections 4.2-4.3): (protocol, method, baseline,
# metric) -> percent change of `method` against `baseline`.
PAPER_CHANGES: tuple[tuple[str, str, str, str, float, str], ...] = (
    # 15.687 -> 14.197 L/min is -9.50 %; the paper labels it 9.85 %, its energy change (eq 38,
    # 94.490 -> 85.182 kJ). The two differ although E = p Q at constant p: the paper's flows and
    # energies cannot both be averages over the same 10-40 s.
    (S42, "flow_optimization", "pseudo_inverse", "mean_system_flow", -9.50,
     "Section 4.2, Figure 10 (15.687 -> 14.197 L/min; the text's 9.85 % is the energy's)"),
    (S42, "flow_optimization", "pseudo_inverse", "mean_theoretical_flow", -12.12,
     "Section 4.2, Figure 8"),
    (S42, "flow_optimization", "pseudo_inverse", "energy", -9.85, "Section 4.2, eq 38"),
    (S43, "anti_saturation_flow_optimization", "anti_saturation", "mean_endpoint_speed", 7.52,
     "Section 4.3; abstract"),
    (S43, "anti_saturation_flow_optimization", "pseudo_inverse", "max_direction_error", -71.73,
     "Section 4.3; abstract"),
    (S43, "anti_saturation_flow_optimization", "anti_saturation", "max_position_error", -20.58,
     "Section 4.3; abstract"),
    (S43, "anti_saturation_flow_optimization", "anti_saturation", "mean_position_error", -42.59,
     "Section 4.3; abstract"),
    (S43, "anti_saturation_flow_optimization", "anti_saturation", "energy", -4.37,
     "Section 4.3, eq 38"),
)


def figures_for(protocol: str, run: str | None = None) -> tuple[PaperFigure, ...]:
    """The paper's figures of one protocol (and run). `protocol` may carry a `_quick` suffix."""
    base = base_protocol_name(protocol)
    return tuple(f for f in PAPER_FIGURES
                 if f.protocol == base and (run is None or f.run == run))


def figure(protocol: str, run: str, metric: str) -> PaperFigure | None:
    """The paper's value of `metric` for `run`, or None when the paper does not give one."""
    for f in figures_for(protocol, run):
        if f.metric == metric:
            return f
    return None


def change(protocol: str, run: str, baseline: str, metric: str) -> float | None:
    """The percent change of `metric` the paper states for `run` against `baseline`, or None."""
    base = base_protocol_name(protocol)
    for proto, r, b, key, pct, _ in PAPER_CHANGES:
        if (proto, r, b, key) == (base, run, baseline, metric):
            return pct
    return None


def base_protocol_name(name: str) -> str:
    """`section_4_3_quick` -> `section_4_3` (quick variants compare with the same figures)."""
    return name[: -len("_quick")] if name.endswith("_quick") else name
