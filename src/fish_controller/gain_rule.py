"""The gain rule of issue 11: the default gains carried over to another fish, not re-swept.

The defaults of the paper's law (``GuidanceGains``, ``InverseSlidingModeGains``) were tuned on
the nominal fish (the packaged ``fish_params.yaml``). Each of them was sized against one
property of that fish (their field comments say which); for another fish, identified by
``fish-identify`` or written by hand, the rule keeps every such ratio and so scales each gain by
the ratio of the new fish's property to the nominal one (docs/design.md, "Gains for another
fish"):

========================  ====================================================================
gain                      scaled by (new / nominal)
========================  ====================================================================
h_u (surge surface)       open-loop surge bandwidth lambda_u = (X_u + 2 X_uu u_l) / m11 at
                          u_l = 0.8 cruise (0.27 1/s nominal: h_u = 1.85 lambda_u)
h_r (yaw-rate surface)    open-loop yaw bandwidth lambda_r = N_r / m33 (2.8 1/s nominal)
c2_u, c2_r (switching)    the fin's surge authority max_thrust / m11 and yaw authority
                          c_t max_thrust sin(bias_max) / m33 (20 % of each), but never above
                          phi / T_beat, the boundary layer over the beat delay (below)
phi_u, u_max              the exact plant's cruise speed (envelope)
phi_r, r_max              the exact plant's tightest-turn yaw rate (envelope)
tau_d                     the tail-beat period 1 / f_max (two beats)
lookahead                 the inverse of the lateral non-minimum-phase zero z (below), so the
                          lateral bandwidth u_d / lookahead stays at 0.58 z, but never faster
                          than the heading loop allows (u_d / lookahead stays at 0.29 k_psi,
                          so it only grows, when z or lambda_r fall)
k_psi                     lambda_r, only downwards (the heading loop stays below the yaw loop)
========================  ====================================================================

The lateral zero: a bias step makes a side force Fy that pushes the fish sideways at once
(v = Fy / (m22 s + Y_v)) and turns it the other way through the yaw torque -c_t Fy
(r = -c_t Fy / (m33 s + N_r)); the lateral rate u psi + v then has a real right-half-plane zero
at the positive root of m33 s^2 + (N_r - u c_t m22) s - u c_t Y_v = 0 (0.34 1/s on the nominal
fish at the shipped paths' 0.08 m/s), above which the fish first moves the wrong way.

The beat delay: the controller sees the fish through one-beat averages (the heading, the
velocity: ``fish_plant.filters.TailBeatFilter``), which lag by half a beat, T_beat = 1 / (2 f_op)
at the beat frequency f_op that holds the design speed (mean thrust = surge drag on the agent
model: f_op = f_max sqrt(drag(0.08 m/s) / max_thrust); 2.2 Hz, T_beat = 0.23 s nominal). A
switching term of gain c2 acting through that delay overshoots by about c2 T_beat before it sees
its own effect; as long as that stays within the boundary layer phi the term turns linear near
the surface, beyond it the term bangs from side to side (a relay with delay: a limit cycle). The
nominal gains sit at c2 T_beat / phi = 0.46 (yaw) and 0.09 (surge). Scaled by the authority
alone, a fish with a strong fin (fin_x6: six times the authority, and a 0.9 Hz beat to hold
0.08 m/s, T_beat = 0.56 s) reaches 1.98, and its bias swings 20-30 times a minute; the cap
c2 <= phi / T_beat (at the rescaled phi) is that overshoot bound itself, with no factor chosen.
It binds on the three x6 fish only (fin_x6 0.50, damping_x6 0.32, stiff_x6 0.55 of the
authority-scaled value).

Everything else (k_x, k_y, c1, gamma, v_f_max, the switches) belongs to the path and the water,
not to the fish, and is kept. The baselines keep their gains (their sweeps are per fish; the
MPC's weights are already normalised to the fin's authority and its model is the given
``FishParams``). For the nominal fish the rule returns nothing, so the defaults (and every
recorded baseline) stay byte for byte.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from fish_controller.asmc import InverseSlidingModeGains
from fish_controller.guidance import GuidanceGains
from fish_plant.envelope import fish_envelope
from fish_plant.params import FishParams

#: m/s, speed at which the lateral zero is evaluated: the shipped paths fly at 0.08 m/s
#: (src/fish_system/scenarios/*.yaml), where the default lookahead was tuned.
DESIGN_SPEED = 0.08
#: -, surge linearisation point as a fraction of the cruise speed (0.1 m/s nominal, where the
#: "open loop 0.27 1/s" of InverseSlidingModeGains.h_u was read).
SURGE_LINEARISATION = 0.8


@dataclass(frozen=True)
class FishProperties:
    """The properties of a fish that the default gains were sized against (module table)."""

    surge_bandwidth: float  # 1/s, lambda_u = (X_u + 2 X_uu u_l) / m11
    yaw_bandwidth: float  # 1/s, lambda_r = N_r / m33
    surge_authority: float  # m/s^2, max_thrust / m11
    yaw_authority: float  # rad/s^2, c_t max_thrust sin(bias_max) / m33
    cruise_speed: float  # m/s, exact plant at f_max, zero bias (envelope)
    max_yaw_rate: float  # rad/s, exact plant in the tightest turn (envelope)
    beat_period: float  # s, 1 / f_max
    beat_delay: float  # s, T_beat = 1 / (2 f_op): half a beat at the design speed (docstring)
    lateral_zero: float  # 1/s, right-half-plane zero of the lateral response (module docstring)


def lateral_zero(params: FishParams, speed: float = DESIGN_SPEED) -> float:
    """Right-half-plane zero [1/s] of the lateral response to the bias at ``speed`` [m/s].

    The positive root of m33 s^2 + (N_r - u c_t m22) s - u c_t Y_v = 0 (module docstring).
    """
    p = params
    a = p.m33
    b = p.n_r - speed * p.c_t * p.m22
    c = -speed * p.c_t * p.y_v
    disc = b * b - 4.0 * a * c
    return (-b + math.sqrt(max(disc, 0.0))) / (2.0 * a)


def design_beat_frequency(params: FishParams, speed: float = DESIGN_SPEED) -> float:
    """Beat frequency f_op [Hz] whose mean thrust balances the surge drag at ``speed`` [m/s].

    On the agent model (the mean thrust scales with f^2, Eq 43's cycle average):
    f_op = f_max sqrt(drag(speed) / max_thrust); beyond f_max the fish cannot hold ``speed``
    and f_max is returned.
    """
    p = params
    return p.f_max * min(1.0, math.sqrt(p.surge_drag(speed) / p.max_thrust))


def fish_properties(params: FishParams) -> FishProperties:
    """The properties of the module table for ``params`` (runs the cached envelope)."""
    p = params
    env = fish_envelope(p)
    u_l = SURGE_LINEARISATION * env.cruise_speed
    return FishProperties(
        surge_bandwidth=(p.x_u + 2.0 * p.x_uu * u_l) / p.m11,
        yaw_bandwidth=p.n_r / p.m33 if p.n_r > 0.0 else (2.0 * p.n_rr * env.max_yaw_rate) / p.m33,
        surge_authority=p.max_thrust / p.m11,
        yaw_authority=p.c_t * p.max_thrust * math.sin(p.bias_max) / p.m33,
        cruise_speed=env.cruise_speed,
        max_yaw_rate=env.max_yaw_rate,
        beat_period=1.0 / p.f_max,
        beat_delay=0.5 / design_beat_frequency(p),
        lateral_zero=lateral_zero(p),
    )


def _authority_shares(
    s: InverseSlidingModeGains, new: FishProperties, old: FishProperties
) -> dict[str, float]:
    """The switching gains scaled by the fin's authority alone (before the beat-delay bound)."""
    return {
        "c2_u": s.c2_u * (new.surge_authority / old.surge_authority),
        "c2_r": s.c2_r * (new.yaw_authority / old.yaw_authority),
    }


def rescaled_gains(
    params: FishParams,
    nominal: FishParams,
    guidance: GuidanceGains | None = None,
    sliding: InverseSlidingModeGains | None = None,
) -> dict[str, Any]:
    """The paper's-law gains for ``params``, scaled from those tuned on ``nominal``.

    Args:
        params: the fish the controller side flies (identified or given).
        nominal: the fish the defaults were tuned on (the packaged parameters).
        guidance: the guidance gains to scale (default: ``GuidanceGains()``).
        sliding: the sliding-mode gains to scale (default: ``InverseSlidingModeGains()``).

    Returns:
        A flat mapping gain name -> value (guidance and sliding-mode names, as a scenario's
        ``controller.gains``) of the gains the rule changes; empty when ``params == nominal``.
    """
    if params == nominal:
        return {}
    g = guidance or GuidanceGains()
    s = sliding or InverseSlidingModeGains()
    new = fish_properties(params)
    old = fish_properties(nominal)

    def ratio(name: str) -> float:
        return float(getattr(new, name)) / float(getattr(old, name))

    phi_u = s.phi_u * ratio("cruise_speed")
    phi_r = s.phi_r * ratio("max_yaw_rate")
    share = _authority_shares(s, new, old)
    out: dict[str, Any] = {
        "h_u": s.h_u * ratio("surge_bandwidth"),
        "h_r": s.h_r * ratio("yaw_bandwidth"),
        # the switching gains: the authority's share, within the beat-delay bound (docstring)
        "c2_u": min(share["c2_u"], phi_u / new.beat_delay),
        "c2_r": min(share["c2_r"], phi_r / new.beat_delay),
        "phi_u": phi_u,
        "phi_r": phi_r,
        "tau_d": s.tau_d * ratio("beat_period"),
        "u_max": g.u_max * ratio("cruise_speed"),
        "r_max": g.r_max * ratio("max_yaw_rate"),
        "lookahead": g.lookahead / min(ratio("lateral_zero"), min(1.0, ratio("yaw_bandwidth"))),
        "k_psi": g.k_psi * min(1.0, ratio("yaw_bandwidth")),
    }
    return {k: float(v) for k, v in out.items()}


def capped_switching_gains(params: FishParams, nominal: FishParams) -> dict[str, float]:
    """The switching gains the beat-delay bound caps for ``params``: name -> the uncapped value.

    Empty when the rule keeps every switching gain at its authority's share (module
    docstring, "The beat delay"), and for the nominal fish.
    """
    rule = rescaled_gains(params, nominal)
    if not rule:
        return {}
    share = _authority_shares(
        InverseSlidingModeGains(), fish_properties(params), fish_properties(nominal)
    )
    return {k: v for k, v in share.items() if rule[k] < v * (1.0 - 1e-12)}


def gain_rule_table(params: FishParams, nominal: FishParams) -> list[tuple[str, float, float]]:
    """(gain, nominal default, rescaled) rows for printing (``fish-identify``, the docs)."""
    g = dataclasses.asdict(GuidanceGains())
    s = dataclasses.asdict(InverseSlidingModeGains())
    defaults = {**g, **s}
    new = rescaled_gains(params, nominal)
    return [(k, float(defaults[k]), float(v)) for k, v in new.items()]


__all__ = [
    "DESIGN_SPEED",
    "FishProperties",
    "capped_switching_gains",
    "design_beat_frequency",
    "fish_properties",
    "gain_rule_table",
    "lateral_zero",
    "rescaled_gains",
]
