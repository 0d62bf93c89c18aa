"""The emulated Cortex-M7 image: the full per-sample path runs and reports counts."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def test_bench_m7_runs_every_config_on_the_emulated_m7() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "avc.cli", "bench", "m7", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    # The image calibrates SysTick against a loop of known length: 40 instructions per
    # 25 MHz tick under -icount shift=0 (1 ns per instruction).
    assert report["instructions_per_tick"] == 40.0
    configs = {c["name"]: c for c in report["configs"]}
    assert set(configs) == {
        "siso-1", "simo-7x4x2", "switched-7", "mixed-7", "projected-7", "simo-7x4x2-can",
        "siso-1-track", "simo-7x4x2-track", "switched-7-track",
        "siso-1-pipelined", "simo-7x4x2-pipelined", "switched-7-pipelined",
        "simo-7x4x2-block8-pipelined", "simo-7x4x2-block32-pipelined",
    }  # fmt: skip
    for c in configs.values():
        assert c["ok"], c["name"]
        assert 0 < c["controller_instructions_per_sample"] < c["isr_instructions_per_sample"]
        assert c["isr_instructions_per_sample"] <= c["isr_max_instructions"] + 40  # a tick's resolution
        shares = c["budget_share"]
        assert set(shares) == {"20000", "50000", "100000"}
        # Share scales with the rate: the same instructions against a smaller budget.
        assert abs(shares["100000"] - 5 * shares["20000"]) < 1e-3
    # Tracking the speed from CAN costs the tracker and, at each speed update, one
    # harmonic's path gains: more on average and much more in the slowest interrupt.
    can, fixed = configs["simo-7x4x2-can"], configs["simo-7x4x2"]
    assert can["isr_instructions_per_sample"] > fixed["isr_instructions_per_sample"]
    assert can["isr_max_instructions"] > 2 * fixed["isr_max_instructions"]
    # Path tracking adds its lock-in and Kalman steps (docs/CONTROL.md section 8).
    for name in ("siso-1", "simo-7x4x2", "switched-7"):
        plain = configs[name]["controller_instructions_per_sample"]
        tracked = configs[name + "-track"]["controller_instructions_per_sample"]
        print(f"{name}: {plain} instructions per sample, {tracked} with path tracking")
        assert plain < tracked
    # More sensors, harmonics and actuators cost more.
    assert (
        configs["simo-7x4x2"]["controller_instructions_per_sample"]
        > configs["siso-1"]["controller_instructions_per_sample"]
    )
    # The board timing model: the interrupt's own instructions (the chips' replay peer
    # taken out) at one cycle each on a 600 MHz core, plus the bus time it polls for, from
    # the data-sheet edge times `avc bench spi` gives (8 ADC frames, 2 DAC frames, LDAC).
    spi = json.loads(
        subprocess.run(
            [sys.executable, "-m", "avc.cli", "bench", "spi", "--json"], capture_output=True, text=True, check=True
        ).stdout
    )
    adc, dac = spi["buses"]
    bus_ns = 8 * adc["frame_ns"] + 2 * dac["frame_ns"]
    bus_ns += dac["settings"]["ldac_setup_ns"] + dac["settings"]["ldac_pulse_ns"]
    assert report["bus_ns_per_sample"] == pytest.approx(bus_ns, abs=0.1)
    for c in configs.values():
        cpu_ns = (c["isr_instructions_per_sample"] - c["spi_peer_instructions_per_sample"]) / 0.6
        waited_ns = 0.0 if c["name"].endswith("-pipelined") else bus_ns  # pipelined: the frames overlap
        assert c["pipelined"] == c["name"].endswith("-pipelined")
        for fs in ("20000", "50000", "100000"):
            expected = (cpu_ns + waited_ns) * float(fs) * 1e-9
            assert c["board_share"][fs] == pytest.approx(expected, abs=2e-4), (c["name"], fs)
    simo = configs["simo-7x4x2"]["board_share"]
    print(f"simo-7x4x2 board share: {simo} (bus {bus_ns / 1000:.2f} us per sample, polled)")
    piped = configs["simo-7x4x2-pipelined"]
    print(f"simo-7x4x2-pipelined board share: {piped['board_share']} ({piped['isr_instructions_per_sample']} "
          "instructions per sample, no bus waited for)")  # fmt: skip
    # Pipelined, the interrupt does what the polled one does without the waits: within a
    # few percent of its instructions (the FIFO reads and the split latch), and at 100 kHz
    # it fits in the period where the polled one cannot.
    for name in ("siso-1", "simo-7x4x2", "switched-7"):
        polled_isr = configs[name]["isr_instructions_per_sample"]
        assert configs[name + "-pipelined"]["isr_instructions_per_sample"] < 1.05 * polled_isr
        assert configs[name]["board_share"]["100000"] > 1.0 > configs[name + "-pipelined"]["board_share"]["100000"]
    # Block adaptation: the gradient's complex products once per block instead of every
    # sample (docs/CONTROL.md section 5), so fewer multiplications and instructions, the
    # more so the longer the block; the per-sample arithmetic left is the demodulation,
    # the phasors' rotation and the output.
    every = configs["simo-7x4x2-pipelined"]
    for block in (8, 32):
        blocked = configs[f"simo-7x4x2-block{block}-pipelined"]
        print(
            f"block {block}: {blocked['controller_instructions_per_sample']} controller, "
            f"{blocked['isr_instructions_per_sample']} interrupt instructions per sample, "
            f"board share at 100 kHz {blocked['board_share']['100000']} "
            f"(every sample: {every['controller_instructions_per_sample']}, {every['board_share']['100000']})"
        )
        assert blocked["multiplications_per_sample"] < every["multiplications_per_sample"]
        assert blocked["controller_instructions_per_sample"] < 0.8 * every["controller_instructions_per_sample"]
    assert (
        configs["simo-7x4x2-block32-pipelined"]["controller_instructions_per_sample"]
        < configs["simo-7x4x2-block8-pipelined"]["controller_instructions_per_sample"]
    )
