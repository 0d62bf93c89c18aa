"""`avc live`: the board in the browser, updated five times a second.

A bokeh server on 127.0.0.1 shows, from the board's stream and status: the level of
each controlled harmonic at each sensor against time and against rpm, the sensors'
spectrum with the mesh orders marked, each actuator's drive against its limit, the
controller's state and faults with their meaning, and start / stop / clear buttons that
send the same requests as `avc control`. The board connection is this program's (or an
`avc serve`'s when the port is busy); every browser tab shares it.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .board_config import sensor_names, sensor_units
from .link import Board, BoardError
from .link import protocol as proto
from .link.stream import split_frame
from .monitor import snapshot

HISTORY_S = 120.0  # level history kept for the plots
SPECTRUM_SAMPLES = 8192
UPDATE_MS = 200
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")


@dataclass
class Feed:
    """What the board sends, kept for the pages: the newest samples per sensor channel,
    the status snapshots of the last HISTORY_S, and the last control result."""

    board: Board
    config: Any = None
    samples: np.ndarray = field(default_factory=lambda: np.zeros((SPECTRUM_SAMPLES, 8), np.float32))
    filled: int = 0
    snapshots: collections.deque = field(default_factory=lambda: collections.deque(maxlen=int(HISTORY_S * 5)))
    message: str = ""
    updates: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)
    stop: threading.Event = field(default_factory=threading.Event)

    def start(self) -> None:
        self.config = self.board.get_config()
        self.board.subscribe(self._on_stream)
        self._stream_sensors()
        threading.Thread(target=self._poll, name="avc-live status", daemon=True).start()

    def close(self) -> None:
        self.stop.set()
        try:
            self.board.stream(0, 1)
        except BoardError:
            pass

    def _stream_sensors(self) -> None:
        b = self.config.board
        mask = 0
        for s in range(int(b.n_sensors)):
            mask |= 1 << int(b.sensor_channel[s])
        self.board.stream(mask, 1)

    def _on_stream(self, frame: proto.Frame) -> None:
        parsed = split_frame(frame.payload)
        if parsed is None:
            return
        head: Any = parsed[0]
        codes = parsed[1]
        mask = int(head.channel_mask)
        channels = [c for c in range(8) if mask >> c & 1]
        if len(channels) != codes.shape[1]:
            return  # DAC channels: not shown here
        volts = (codes.astype(np.float32) + 0.5) * (float(self.config.board.adc_vref_v) / 4096)
        n = volts.shape[0]
        with self.lock:
            self.samples = np.roll(self.samples, -n, axis=0)
            self.samples[-n:, channels] = volts[-SPECTRUM_SAMPLES:]
            self.filled = min(SPECTRUM_SAMPLES, self.filled + n)

    def _poll(self) -> None:
        last_config = time.monotonic()
        while not self.stop.is_set():
            try:
                st = self.board.status()
                if time.monotonic() - last_config > 2.0:
                    config = self.board.get_config()
                    board_now = proto.ffi.addressof(config, "board")
                    board_was = proto.ffi.addressof(self.config, "board")
                    if bytes(proto.ffi.buffer(board_now)) != bytes(proto.ffi.buffer(board_was)):
                        self.config = config
                        self._stream_sensors()
                    self.config = config
                    last_config = time.monotonic()
                snap = snapshot(st, self.config)
                with self.lock:
                    self.updates += 1
                    self.snapshots.append((self.updates, snap))
            except (BoardError, OSError) as exc:
                with self.lock:
                    self.message = f"board: {exc}"
            self.stop.wait(UPDATE_MS / 1000.0)

    def control(self, action: str) -> None:
        try:
            self.board.control(action)
            text = f"{action}: done"
        except BoardError as exc:
            text = f"{action}: {exc}"
        with self.lock:
            self.message = text


def make_document(doc: Any, feed: Feed) -> None:
    import importlib

    from bokeh.layouts import column, row
    from bokeh.plotting import figure

    models: Any = importlib.import_module("bokeh.models")  # its names are made at run time
    Button, CheckboxGroup, ColumnDataSource, Div = (
        models.Button,
        models.CheckboxGroup,
        models.ColumnDataSource,
        models.Div,
    )
    FactorRange, Range1d, Select, Span = models.FactorRange, models.Range1d, models.Select, models.Span

    names = sensor_names(feed.config.board)
    units = sensor_units(feed.config.board)
    unit_label = "dB re 1 um/s^2" if units and units[0][0] == "m/s^2" else f"dB re 1 {units[0][0] if units else 'V'}"
    level = ColumnDataSource({"t": [], "rpm": [], **{n: [] for n in names}}, name="levels")
    spectrum = ColumnDataSource({"f": [], **{n: [] for n in names}}, name="spectrum")
    drive = ColumnDataSource({"name": [], "amplitude": [], "limit": []}, name="drive")

    chosen = Select(title="harmonic", value="1", options=[str(k + 1) for k in range(8)], name="harmonic", width=90)
    p_time = figure(title="harmonic level at each sensor", x_axis_label="time, s", y_axis_label=unit_label,
                    height=300, width=640, name="levels_time")  # fmt: skip
    p_rpm = figure(title="harmonic level against speed", x_axis_label="speed, 1/min", y_axis_label=unit_label,
                   height=300, width=640, name="levels_rpm")  # fmt: skip
    p_spec = figure(title="spectrum (sensors, volts at the ADC pin)", x_axis_label="frequency, Hz",
                    y_axis_label="dB re 1 V^2", height=320, width=1280, name="spectrum_plot")  # fmt: skip
    # One key in HTML and check boxes to show or hide a sensor: bokeh's canvas legends
    # are drawn again with every update, which costs a browser more than the plots.
    renderers: dict[str, list[Any]] = {n: [] for n in names}
    for i, n in enumerate(names):
        color = COLORS[i % len(COLORS)]
        renderers[n] += [
            p_time.line("t", n, source=level, color=color),
            p_rpm.scatter("rpm", n, source=level, color=color, size=3),
            p_spec.line("f", n, source=spectrum, color=color),
        ]
    key = Div(
        text="sensors: " + " ".join(
            f'<span style="color:{COLORS[i % len(COLORS)]}"><b>&#9632; {n}</b></span>' for i, n in enumerate(names)
        ),
        width=820, height=24,
    )  # fmt: skip
    shown = CheckboxGroup(labels=names, active=list(range(len(names))), inline=True, name="shown")

    def show(_attr: str, _old: Any, active: list[int]) -> None:
        for i, n in enumerate(names):
            for r in renderers[n]:
                r.visible = i in active

    shown.on_change("active", show)
    orders = [Span(location=0, dimension="height", line_dash="dashed", line_color="black", visible=False)
              for _ in range(8)]  # fmt: skip
    for span in orders:
        p_spec.add_layout(span)
    p_drive: Any = figure(title="drive against its limit", x_range=FactorRange(), y_axis_label="peak drive, V",
                          height=300, width=400, name="drive_plot")  # fmt: skip
    p_drive.vbar(x="name", top="amplitude", source=drive, width=0.5)
    limit = Span(location=0, dimension="width", line_color="red", line_width=2)
    p_drive.add_layout(limit)
    p_drive.y_range = Range1d(start=0, end=1)
    # Fixed sizes: a Div whose text changes would otherwise lay out the whole page again.
    state = Div(text="waiting for the board", name="state", width=820, height=60)
    counter = ColumnDataSource({"updates": [0]}, name="updates")  # data, not text: no layout
    buttons = []
    for action in ("start", "stop", "clear"):
        button = Button(label=action.capitalize(), name=f"button_{action}", width=90)
        button.on_click(lambda _e=None, a=action: threading.Thread(target=feed.control, args=(a,)).start())
        buttons.append(button)

    view: dict[str, Any] = {"sent": 0, "harmonic": 0, "t0": None, "spans": None, "drives": None}

    def column_data(snaps: list[tuple[int, dict[str, Any]]], k: int) -> dict[str, Any]:
        t0 = view["t0"]
        out: dict[str, Any] = {
            "t": np.array([s["time"] - t0 for _, s in snaps]),
            "rpm": np.array([s["speed"]["rpm"] for _, s in snaps]),
        }
        for n in names:
            out[n] = np.array(
                [
                    (s["harmonics"][k]["levels"][n]["now_db"] if k < len(s["harmonics"]) else None) or np.nan
                    for _, s in snaps
                ]  # fmt: skip
            )
        return out

    def update() -> None:
        # Only what changed goes to the browser: new level points are streamed, settings
        # are set when they differ (a page that falls behind would delay its buttons).
        with feed.lock:
            snaps = list(feed.snapshots)
            samples = feed.samples[-feed.filled :].copy() if feed.filled else None
            message, updates = feed.message, feed.updates
        if snaps:
            if view["t0"] is None:
                view["t0"] = snaps[0][1]["time"]
            k = int(chosen.value) - 1
            if k != view["harmonic"]:
                view["harmonic"], view["sent"] = k, 0
                level.data = column_data([], k)
            fresh = [(q, s) for q, s in snaps if q > view["sent"]]
            if fresh:
                level.stream(column_data(fresh, k), rollover=int(HISTORY_S * 1000 / UPDATE_MS))
                view["sent"] = fresh[-1][0]
            last = snaps[-1][1]
            options = [str(j + 1) for j in range(max(1, len(last["harmonics"])))]
            if chosen.options != options:
                chosen.options = options
            spans = [h["frequency_hz"] for h in last["harmonics"]]
            if spans != view["spans"]:
                view["spans"] = spans
                for j, span in enumerate(orders):
                    span.visible = j < len(spans)
                    if j < len(spans):
                        span.location = spans[j]
            drives = last["drives"]
            drive.data = {"name": [d["name"] for d in drives], "amplitude": [d["amplitude_v"] for d in drives],
                          "limit": [d["limit_v"] for d in drives]}  # fmt: skip
            names_now = [d["name"] for d in drives]
            if names_now != view["drives"]:
                view["drives"] = names_now
                p_drive.x_range.factors = names_now
            top = max([d["limit_v"] for d in drives] + [1.0])
            if limit.location != top:
                p_drive.y_range.end = 1.1 * top
                limit.location = top
            faults = "".join(f"<br><b>FAULT {f['name']}</b>: {f['meaning']}" for f in last["faults"])
            failed = f"<br>failed sensors: {', '.join(last['failed_sensors'])}" if last["failed_sensors"] else ""
            text = (
                f"<b>{last['state']}</b> ({last['state_meaning']}), output gain {last['output_gain']:.2f}; speed "
                f"{last['speed']['rpm']:.0f} 1/min from {last['speed']['source']}, gear {last['speed']['gear']}"
                f"{faults}{failed}" + (f"<br>{message}" if message else "")
            )
            if state.text != text:
                state.text = text
        if samples is not None and samples.shape[0] >= 1024:
            from scipy.signal import welch

            fs = float(feed.config.board.fs_hz)
            b = feed.config.board
            cols = [int(b.sensor_channel[s]) for s in range(len(names))]
            f, pxx = welch(samples[:, cols], fs=fs, nperseg=min(2048, samples.shape[0]), axis=0, scaling="spectrum")
            spectrum.data = {"f": f, **{n: 10 * np.log10(np.maximum(pxx[:, i], 1e-20)) for i, n in enumerate(names)}}
        counter.data = {"updates": [updates]}

    doc.add_periodic_callback(update, UPDATE_MS)
    doc.add_root(counter)
    doc.title = "avc live"
    doc.add_root(
        column(
            row(*buttons, chosen, state),
            row(key),
            row(shown),
            row(p_time, p_rpm),
            row(p_spec),
            row(p_drive),
        )
    )


def serve(board: Board, http_port: int, open_browser: bool) -> None:
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler
    from bokeh.server.server import Server

    feed = Feed(board)
    feed.start()
    origins = [f"127.0.0.1:{http_port}", f"localhost:{http_port}"]
    server = Server(
        {"/": Application(FunctionHandler(lambda doc: make_document(doc, feed)))},
        port=http_port,
        address="127.0.0.1",
        allow_websocket_origin=origins,
    )
    server.start()
    print(f"live view on http://127.0.0.1:{http_port}/ (Ctrl-C stops)", flush=True)
    if open_browser:
        server.io_loop.add_callback(server.show, "/")
    try:
        server.io_loop.start()
    finally:
        feed.close()
