"""`fish-observer`: the disturbance observer (``fish_observer.block.ObserverBlock``) as a node.

Publishes /fish/observer/disturbance (d_hat, body frame) stamped t_k from /fish/state/twist
stamped t_k and the fin command of the step before (step 3 of ``ClosedLoop.step``): in
lockstep joined on stamps (the fin of "step -1" is (0, 0)); in real time with the latest fin
command. Parameters: the common ones and ``observer_gain``, ``switch_times``, ``switch_on``
(fish_system.ros_params).

With ``observer_fin_phase`` (and ``observer_tail_sync``, default true) it also reads
/fish/fin/state, the tail as the servo measures it (FISH_TAIL through the serial bridge, or the
simulated plant's servo), and corrects its servo model by each message
(``ObserverBlock.tail_measurement``); /diagnostics counts the measurements (received, stale,
refused) and shows the last phase correction.
No start gate waits for that topic: a plant that does not publish it leaves the model running
on the commands alone.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus

from fish_msgs_py import graph
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.errors import NonFiniteError
from fish_msgs_py.topics import DIST_HAT, FIN, TAIL_STATE, TWIST
from fish_nodes.base import ParamSpec, run_node_main
from fish_nodes.block_node import BlockNode, Inlet, Triple
from fish_system.ros_params import build_observer
from fish_system.safety import tail_silence


class ObserverNode(BlockNode):
    """d_hat_k from nu_k and fin command k-1 (see module docstring)."""

    SPEC = graph.OBSERVER
    OUTPUTS = (DIST_HAT,)
    EXTRA_PARAMS = (
        ParamSpec("observer_gain", 0.78, "NDO gain K (Eq 9; paper Section 4)", "1/s", 1e-3, 1e3),
        ParamSpec("switch_times", (0.0,), "times the observer output is switched", "s"),
        ParamSpec("switch_on", (True,), "on (true) or off at each of switch_times"),
        # --- issue 10 hook: the observer kind and its options (fish_observer.block) ---
        ParamSpec("observer_kind", "paper", "observer: paper (Eq 9-10) or internal_model"),
        ParamSpec("observer_frequencies", (1.0,), "internal model's wave frequencies", "rad/s"),
        ParamSpec(
            "observer_bandwidth", 0.8, "internal model's poles at -bandwidth", "rad/s", 1e-3, 1e3
        ),
        ParamSpec("observer_estimate_frequency", False, "estimate the wave frequency (FLL)"),
        ParamSpec("observer_fin_map", True, "internal model on the identified fin map"),
        ParamSpec(
            "observer_fin_phase", False, "internal model on Eq 43 at the servo model's tail phase"
        ),
        ParamSpec(
            "observer_tail_sync", True, "with observer_fin_phase: /fish/fin/state corrects it"
        ),
        # --- end of issue 10 hook ---
    )
    HOLD_ACTION = "publishing the last valid disturbance estimate"

    def __init__(self, **kwargs: Any) -> None:
        """Build the observer block from the node's parameters and wire the topics."""
        super().__init__(**kwargs)
        self.block = build_observer(self.param_values, self.fish_params)
        self.wire()
        self.tail_counts = {"tail_received": 0, "tail_stale": 0, "tail_refused": 0}
        self._tail_last: float | None = None  # monotonic [s] of the last measured tail
        self._tail_warned = False
        cfg = self.block.config
        if cfg.fin_phase and cfg.tail_sync:
            self._tail_codec = PlanarCodec(TAIL_STATE)
            self.add_input(TAIL_STATE, self._on_tail, wait=False, defer=False)

    def _on_tail(self, raw: bytes) -> None:
        """A measured tail: correct the servo model (module docstring); never raises."""
        ns, phi, freq, bias = self._tail_codec.unpack(raw)
        self.tail_counts["tail_received"] += 1
        self._tail_last = time.monotonic()
        if not self.lockstep and self.origin_ns is None:  # before the arm: no time base yet
            self.tail_counts["tail_stale"] += 1
            return
        model = self.block.phase_model
        assert model is not None  # subscribed only with fin_phase
        waiting = model.pending
        try:
            t_m = self.time_of(self.key_of(ns))  # lockstep: the step's own time, as the core
            d_phi = self.block.tail_measurement(t_m, phi, freq, bias)
        except (NonFiniteError, ValueError) as exc:  # not finite, or off the lockstep grid
            self.tail_counts["tail_refused"] += 1
            self.get_logger().warning(f"/fish/fin/state refused: {exc}")
            return
        if self.tail_counts["tail_received"] == 1:
            self.get_logger().info(
                f"first measured tail on {TAIL_STATE.name} (t = {t_m:.3f} s): the servo model "
                "follows it"
            )
        if d_phi is None and model.pending <= waiting:  # neither applied nor waiting: too old
            self.tail_counts["tail_stale"] += 1

    def extra_statuses(self) -> list[DiagnosticStatus]:
        """Real time with the tail-phase observer: a WARN while no measured tail comes in."""
        statuses = super().extra_statuses()
        cfg = self.block.config
        if self.lockstep or not (cfg.fin_phase and cfg.tail_sync):
            return statuses
        why = tail_silence(time.monotonic(), self.armed_at, self._tail_last)
        if why:
            if not self._tail_warned:
                self.get_logger().warning(why)
                self._tail_warned = True
            statuses.append(self.watch_status(DiagnosticStatus.WARN, "tail", why))
        else:
            self._tail_warned = False
        return statuses

    def diagnostic_values(self) -> dict[str, Any]:
        """The block node's values plus the tail corrections (with fin_phase)."""
        values = super().diagnostic_values()
        model = self.block.phase_model
        if model is not None:
            values.update(self.tail_counts)
            values["tail_corrections"] = model.corrections
            if model.last_correction is not None:
                values["last_tail_correction_rad"] = f"{model.last_correction:.4f}"
        return values

    def inlets(self) -> tuple[Inlet, ...]:
        """The fin command of the step before, and the twist."""
        fin = Inlet(FIN, width=2, offset=1, initial=(0.0, 0.0), latest_in_realtime=True)
        return (fin, Inlet(TWIST))

    def step_block(self, t: float, inputs: Sequence[tuple[float, ...]]) -> tuple[Triple, ...]:
        """d_hat at t (Eq 9-10) from the twist and the previous fin command."""
        fin_prev, nu = inputs
        d = self.block.step(t, np.array(nu), (fin_prev[0], fin_prev[1]))
        return ((float(d[0]), float(d[1]), float(d[2])),)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``fish-observer``."""
    sys.exit(run_node_main(ObserverNode, "fish-observer", args))


if __name__ == "__main__":
    main()
