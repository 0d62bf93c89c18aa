"""`avc bench m7`: instructions per sample on an emulated Cortex-M7.

Builds the bare-metal image (firmware/arm, Debian's arm-none-eabi toolchain), runs it in
QEMU's mps2-an500 with ``-icount shift=0`` (one instruction = 1 ns of virtual time) and
converts the SysTick counts the image prints into instructions, calibrated in the image
against a loop of known length. Instructions are not cycles: the M7 dual-issues some
pairs and stalls on others; the board's own DWT cycle count (sample-loop status) is the
figure for real hardware.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

from .native.builder import NativeBuildError, repo_root

CPU_HZ = 600_000_000
RATES_HZ = (20000, 50000, 100000)
# The board timing model's assumption: one cycle per instruction. The M7 dual-issues some
# pairs (fewer cycles) and waits on a cache or bus miss (more); code and data in TCM, as
# the board links the sample path, keep it near one. Not measured on silicon.
CYCLES_PER_INSTRUCTION = 1.0


def build_image(root: Path) -> Path:
    build_dir = root / "build" / "arm"
    toolchain = root / "firmware" / "arm" / "toolchain.cmake"
    for tool in ("cmake", "arm-none-eabi-g++"):
        if shutil.which(tool) is None:
            raise NativeBuildError(f"{tool} not found: `make setup` installs the ARM toolchain")
    commands = [
        ["cmake", "-S", str(root / "firmware" / "arm"), "-B", str(build_dir), f"-DCMAKE_TOOLCHAIN_FILE={toolchain}"],
        ["cmake", "--build", str(build_dir), "--target", "m7_bench.elf"],
    ]
    for command in commands:
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            raise NativeBuildError(f"{' '.join(command)} failed:\n{result.stdout[-2000:]}{result.stderr[-2000:]}")
    return build_dir / "m7_bench.elf"


def run_image(image: Path, timeout_s: float = 120.0) -> list[dict[str, Any]]:
    qemu = shutil.which("qemu-system-arm")
    if qemu is None:
        raise NativeBuildError("qemu-system-arm not found: `make setup` installs it")
    command = [
        qemu,
        "-M",
        "mps2-an500",
        "-nographic",
        "-semihosting-config",
        "enable=on,target=native",
        "-icount",
        "shift=0",
        "-kernel",
        str(image),
    ]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=timeout_s, check=False, stdin=subprocess.DEVNULL
    )
    # QEMU writes semihosting output to its stderr.
    lines = [json.loads(line) for line in (result.stdout + result.stderr).splitlines() if line.startswith("{")]
    if result.returncode != 0:
        raise RuntimeError(f"emulated image exited with {result.returncode}: {result.stdout}{result.stderr}")
    return lines


def bus_ns_per_sample() -> float:
    """The time the polled sample interrupt waits for its buses: 8 ADC frames, 2 DAC
    frames and the LDAC pulse at the board's SCK and data-sheet delays (avc bench spi).
    With bus_pipeline none of it is waited for: the frames run while the interrupt
    computes, and the LDAC low time overlaps the collection of the ADC words (the
    emulated interrupt's own instructions include that)."""
    from . import bench_spi

    spi = bench_spi.run()
    return float(spi["adc_bus_ns_per_sample_8ch"] + spi["dac_bus_ns_per_sample"])


def board_share(isr_instructions: float, peer_instructions: float, bus_ns: float, fs_hz: float) -> float:
    """Share of the sample period the interrupt takes on the board (a model, not a
    measurement): its own instructions at CYCLES_PER_INSTRUCTION (the emulation's replay
    peer, which stands in for the chips, taken out) plus the bus time it waits (0 for a
    pipelined configuration)."""
    cpu_ns = (isr_instructions - peer_instructions) * CYCLES_PER_INSTRUCTION / CPU_HZ * 1e9
    return (cpu_ns + bus_ns) * fs_hz / 1e9


def report(lines: list[dict[str, Any]], bus_ns: float | None = None) -> dict[str, Any]:
    calibration = next(line for line in lines if "calibration" in line)
    per_tick = calibration["instructions"] / calibration["ticks"]
    bus = bus_ns_per_sample() if bus_ns is None else bus_ns
    configs = []
    for line in lines:
        if "name" not in line:
            continue
        n = line["samples"]
        pipelined = bool(line.get("pipelined", 0))
        waited_ns = 0.0 if pipelined else bus
        controller = (line["controller_ticks"] - line["baseline_ticks"]) * per_tick / n
        isr = (line["isr_ticks"] - line["isr_baseline_ticks"]) * per_tick / n
        configs.append(
            {
                "name": line["name"],
                "controller_instructions_per_sample": round(controller, 1),
                "isr_instructions_per_sample": round(isr, 1),
                # the slowest single interrupt (a speed update refreshes a harmonic's gains)
                "isr_max_instructions": round((line["isr_max_ticks"] - line["isr_max_baseline_ticks"]) * per_tick, 0),
                "spi_peer_instructions_per_sample": round(line["peer_ticks"] * per_tick / n, 1),
                "multiplications_per_sample": line["multiplications_per_sample"],
                "budget_share": {str(fs): round(isr / (CPU_HZ / fs), 4) for fs in RATES_HZ},
                "pipelined": pipelined,
                "bus_waited_ns_per_sample": round(waited_ns, 1),
                "board_share": {
                    str(fs): round(board_share(isr, line["peer_ticks"] * per_tick / n, waited_ns, fs), 4)
                    for fs in RATES_HZ
                },
                "ok": bool(line["ok"]),
            }
        )
    return {
        "cpu_hz": CPU_HZ,
        "instructions_per_tick": per_tick,
        "cycles_per_instruction_assumed": CYCLES_PER_INSTRUCTION,
        "bus_ns_per_sample": round(bus, 1),
        "configs": configs,
    }


def run() -> dict[str, Any]:
    root = repo_root()
    if root is None:
        raise NativeBuildError("avc bench m7 needs the source checkout (firmware/arm)")
    return report(run_image(build_image(root)))


def format_table(rep: dict[str, Any]) -> str:
    head = f"{'config':<29}{'controller':>11}{'isr':>8}{'max':>7}{'peer':>6}" + "".join(
        f"{f'@{fs // 1000}k':>8}" for fs in RATES_HZ
    )
    lines = ["instructions per sample on the emulated Cortex-M7; share of a 600 MHz budget", head, "-" * len(head)]
    for c in rep["configs"]:
        shares = "".join(f"{100 * c['budget_share'][str(fs)]:>7.1f}%" for fs in RATES_HZ)
        lines.append(
            f"{c['name']:<29}{c['controller_instructions_per_sample']:>11.0f}"
            f"{c['isr_instructions_per_sample']:>8.0f}{c['isr_max_instructions']:>7.0f}"
            f"{c['spi_peer_instructions_per_sample']:>6.0f}{shares}"
        )
    lines.append("controller: Controller::step alone; isr: SampleLoop::on_sample (8 ADC frames, controller,")
    lines.append("DAC words + LDAC, ring push), including the replay peer's share shown as peer; max: the slowest")
    lines.append("single interrupt. -can: orders of the gear's mesh, the speed tracked from 100 Hz CAN frames;")
    lines.append("-track: online path tracking; -blockN: one coefficient update per N samples (update_block).")
    lines.append("")
    lines.append(
        f"board timing model: the interrupt's instructions (peer out) at {rep['cycles_per_instruction_assumed']:g} "
        f"cycle each plus {rep['bus_ns_per_sample'] / 1000:.2f} us of bus it polls for (-pipelined: none, the "
        "frames run while it computes), as a share of the sample period"
    )
    head = f"{'config':<29}" + "".join(f"{f'@{fs // 1000}k':>8}" for fs in RATES_HZ)
    lines += [head, "-" * len(head)]
    for c in rep["configs"]:
        lines.append(f"{c['name']:<29}" + "".join(f"{100 * c['board_share'][str(fs)]:>7.1f}%" for fs in RATES_HZ))
    return "\n".join(lines)
