"""The shipped Foxglove layout (``docs/foxglove/fish_layout.json``), built from the topics.

Built with ``foxglove.layouts`` (the SDK's layout model, format version 1), from the topic
names of the contract and of the live view, so a renamed topic cannot leave the layout
behind (``tests/unit/test_live_view.py`` checks the shipped file equals :func:`layout_json`).
Panels:

- **Trajectory map**: a 3D panel seen from above in frame ``world`` with the reference path,
  the fish's trail and its pose (an arrow), following the fish (``/tf``); beside it an x-y
  plot of the pose and the reference pose, which also works on a bag opened directly;
- **Tracking error**: x - x_d, y - y_d and the distance [m] (``/fish/view/tracking_error``);
- **Fin**: tail-beat frequency f [Hz] and bias delta0 [rad] (``/fish/fin/command``);
- **Observer vs truth**: d_hat against the injected d on each axis, and the current estimate
  against the true current.

Regenerate the file after changing this module::

    .venv/bin/python -m fish_system.foxglove_layout > docs/foxglove/fish_layout.json
"""

from __future__ import annotations

import json
import sys
from typing import Any

from fish_msgs_py.topics import (
    BASE_LINK,
    CURRENT_HAT,
    CURRENT_TRUE,
    DIST_HAT,
    DIST_TRUE,
    FIN,
    POSE,
    REF_POSE,
    WORLD,
)
from fish_system.live_view import REFERENCE_PATH, TRACKING_ERROR, TRAIL

#: Colours of a quantity and of its reference or truth (Foxglove's default palette order).
_MEASURED, _REFERENCE, _THIRD = "#4e98e2", "#f5774d", "#61cbff"


def _series(fl: Any, value: str, label: str, color: str, **kw: Any) -> Any:
    return fl.PlotSeries(value=value, label=label, color=color, enabled=True, **kw)


def _plot(fl: Any, title: str, y_label: str, series: list[Any]) -> Any:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=series, y_axis_label=y_label, show_legend=True, legend_display="top"
        ),
    )


def build_layout() -> Any:
    """The layout as a ``foxglove.layouts.Layout`` (module docstring)."""
    import foxglove.layouts as fl  # third-party

    pose, ref = POSE.name, REF_POSE.name
    three_d = fl.ThreeDeePanel(
        title="Trajectory map",
        config=fl.ThreeDeeConfig(
            follow_tf=WORLD,
            fixed_frame=WORLD,
            follow_mode="follow-none",
            camera_state=fl.ThreeDeeCameraState(perspective=False, distance=8.0, phi=0.0),
            topics={
                REFERENCE_PATH: fl.BaseRendererPosesTopicSettings(
                    visible=True, type="line", line_width=0.02, gradient=(_REFERENCE, _REFERENCE)
                ),
                TRAIL: fl.BaseRendererPosesTopicSettings(
                    visible=True, type="line", line_width=0.03, gradient=(_MEASURED, _MEASURED)
                ),
                pose: fl.BaseRendererPoseTopicSettings(
                    visible=True, type="arrow", arrow_scale=(0.3, 0.06, 0.06), color=_MEASURED
                ),
                ref: fl.BaseRendererPoseTopicSettings(
                    visible=True, type="arrow", arrow_scale=(0.2, 0.04, 0.04), color=_REFERENCE
                ),
            },
            transforms={f"frame:{BASE_LINK}": fl.BaseRendererLayerSettingsTransform(visible=True)},
        ),
    )
    xy = fl.PlotPanel(
        title="Trajectory x-y [m]",
        config=fl.PlotConfig(
            paths=[
                _series(
                    fl,
                    f"{pose}.pose.position.y",
                    "fish",
                    _MEASURED,
                    x_value_path=f"{pose}.pose.position.x",
                ),
                _series(
                    fl,
                    f"{ref}.pose.position.y",
                    "reference",
                    _REFERENCE,
                    x_value_path=f"{ref}.pose.position.x",
                ),
            ],  # fmt: skip
            x_axis_val="custom",
            time_range="all",
            axis_scales_mode="lockedScales",
            x_axis_label="x [m]",
            y_axis_label="y [m]",
            show_legend=True,
            legend_display="top",
        ),
    )
    error = _plot(
        fl,
        "Tracking error [m]",
        "m",
        [
            _series(fl, f"{TRACKING_ERROR}.vector.z", "|e|", _MEASURED),
            _series(fl, f"{TRACKING_ERROR}.vector.x", "x - x_d", _REFERENCE),
            _series(fl, f"{TRACKING_ERROR}.vector.y", "y - y_d", _THIRD),
        ],
    )
    fin = _plot(
        fl,
        "Fin: frequency f [Hz], bias delta0 [rad]",
        "Hz, rad",
        [
            _series(fl, f"{FIN.name}.vector.x", "f [Hz]", _MEASURED),
            _series(fl, f"{FIN.name}.vector.y", "delta0 [rad]", _REFERENCE),
        ],
    )

    def estimate_vs_truth(axis: str, field: str, unit: str) -> Any:
        return _plot(
            fl,
            f"Observer {axis} [{unit}]: d_hat vs d",
            unit,
            [
                _series(fl, f"{DIST_HAT.name}.wrench.{field}", "d_hat", _MEASURED),
                _series(fl, f"{DIST_TRUE.name}.wrench.{field}", "d (truth)", _REFERENCE),
            ],
        )

    current = _plot(
        fl,
        "Current [m/s]: estimate vs truth",
        "m/s",
        [
            _series(fl, f"{CURRENT_HAT.name}.twist.linear.x", "v_fx estimate", _MEASURED),
            _series(fl, f"{CURRENT_TRUE.name}.twist.linear.x", "v_fx truth", _REFERENCE),
            _series(fl, f"{CURRENT_HAT.name}.twist.linear.y", "v_fy estimate", _THIRD),
            _series(fl, f"{CURRENT_TRUE.name}.twist.linear.y", "v_fy truth", "#ffa600"),
        ],
    )

    def column(*panels: Any) -> Any:
        return fl.SplitContainer(
            direction="column", items=[fl.SplitItem(content=p) for p in panels]
        )

    observer = fl.TabContainer(
        tabs=[
            fl.TabItem(
                title="Observer vs truth",
                content=column(
                    estimate_vs_truth("x", "force.x", "N"),
                    estimate_vs_truth("y", "force.y", "N"),
                    estimate_vs_truth("yaw", "torque.z", "N m"),
                ),
            ),
            fl.TabItem(title="Current", content=column(current)),
        ]
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=1.2, content=column(three_d, xy)),
                fl.SplitItem(proportion=1.0, content=column(error, fin)),
                fl.SplitItem(proportion=1.0, content=observer),
            ],
        )
    )


def layout_json() -> str:
    """The layout file's text: the SDK's JSON, indented, with a final newline."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


def main() -> int:
    """Print the layout JSON (module docstring)."""
    sys.stdout.write(layout_json())
    return 0


if __name__ == "__main__":
    sys.exit(main())
