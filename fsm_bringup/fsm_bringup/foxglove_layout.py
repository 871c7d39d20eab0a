"""The Foxglove layout shipped with the suite: `fsm_bringup/foxglove/fsm.json`.

Built with foxglove-sdk's layout types, so the file is a layout Foxglove reads; regenerate
after a change with `python -m fsm_bringup.foxglove_layout > fsm_bringup/fsm_bringup/foxglove/fsm.json`
(a test checks it is current). Panels: the live error RMS and the error spectrum (from the
analysis node: `fsm-launch --record`), measured angle and command, the mode over time, the
controller's parameters, and the diagnostics of every node.
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

from fsm_analysis.live import LiveSettings
from fsm_msgs_py import topics


def _t(spec: topics.TopicSpec) -> str:
    return topics.resolve(spec.name)


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    paths = [
        fl.PlotSeries(value=value, label=label, enabled=True, timestamp_method='headerStamp')
        for value, label in series
    ]
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths, show_legend=True))


def layout() -> fl.Layout:
    """The layout."""
    stats = _t(topics.ERROR_STATS)
    asd = _t(topics.ERROR_SPECTRUM)
    # error_asd rows: frequency, tip, tilt (each nperseg/2 + 1 bins); slices are inclusive
    n = LiveSettings().asd_nperseg // 2 + 1
    error = fl.PlotPanel(
        title='Error RMS (rolling) [rad]',
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f'{stats}.data[2]', label='tip RMS', enabled=True),
                fl.PlotSeries(value=f'{stats}.data[5]', label='tilt RMS', enabled=True),
            ],
            show_legend=True,
        ),
    )
    spectrum = fl.PlotPanel(
        title='Error ASD [rad/sqrt(Hz)] vs Hz',
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f'{asd}.data[{n}:{2 * n - 1}]', label='tip', enabled=True),
                fl.PlotSeries(value=f'{asd}.data[{2 * n}:{3 * n - 1}]', label='tilt', enabled=True),
            ],
            x_axis_val='currentCustom',
            x_axis_path=fl.PlotXAxisPath(value=f'{asd}.data[0:{n - 1}]', enabled=True),
            show_legend=True,
        ),
    )
    meas = _t(topics.MEASURED)
    cmd = _t(topics.COMMAND)
    measured = _plot(
        'Measured angle [rad]', [(f'{meas}.vector.x', 'tip'), (f'{meas}.vector.y', 'tilt')]
    )
    command = _plot('Command [V]', [(f'{cmd}.vector.x', 'tip'), (f'{cmd}.vector.y', 'tilt')])
    mode = fl.RawMessagesPanel(
        title='Mode', config=fl.RawMessagesConfig(topic_path=f'{_t(topics.CONTROLLER_MODE)}.data')
    )
    diagnostics = fl.DiagnosticsSummaryPanel(
        title='Diagnostics',
        config=fl.DiagnosticsSummaryConfig(
            topic_to_render=_t(topics.DIAGNOSTICS), sort_by_level=True
        ),
    )
    params = fl.ParametersPanel(title='Controller parameters')

    def column(*panels: fl.BasePanel) -> fl.SplitContainer:
        share = 1.0 / len(panels)
        return fl.SplitContainer(
            direction='column', items=[fl.SplitItem(proportion=share, content=p) for p in panels]
        )

    return fl.Layout(
        content=fl.SplitContainer(
            direction='row',
            items=[
                fl.SplitItem(proportion=0.5, content=column(error, spectrum, measured)),
                fl.SplitItem(proportion=0.3, content=column(command, mode, diagnostics)),
                fl.SplitItem(proportion=0.2, content=params),
            ],
        )
    )


def render() -> str:
    """The layout file's text (pretty-printed JSON)."""
    return json.dumps(json.loads(layout().to_json()), indent=2, sort_keys=True) + '\n'


def main() -> int:
    """Print the layout."""
    print(render(), end='')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
