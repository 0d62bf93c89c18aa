"""`avc bench spi`: the bus timing re-derived from the board's edge spacings in Python
(a second implementation of the data-sheet arithmetic) meets every parameter, and the
highest sample rate it derives is the one the firmware enforces."""

from __future__ import annotations

import json
import subprocess
import sys


def test_every_parameter_is_met_and_the_rate_limit_agrees_with_the_board() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "avc.cli", "bench", "spi", "--json"], capture_output=True, text=True, check=True
    ).stdout
    report = json.loads(out)
    for bus in report["buses"]:
        assert bus["settings"]["ok"]
        for p in bus["parameters"]:
            assert p["ok"], f"{bus['chip']} {p['name']}: {p['value_ns']} ns against {p['limit_ns']} ns"
    # 8 ADC frames of 244 LPSPI cycles, 2 DAC words of 233, at 240 MHz, the LDAC waits
    # (45 + 110 ns) and 1.5 us of sample path: 11.73 us.
    expected = 1e9 / ((8 * 244 + 2 * 233) / 0.240 + 155 + 1500)
    assert abs(report["max_rate_8ch_hz"] - expected) < 2.0
    assert abs(report["board_refuses_above_hz"] - report["max_rate_8ch_hz"]) < 1.0
    assert report["highest_pit_rate_8ch_hz"] == 80000  # 24 MHz / 300
