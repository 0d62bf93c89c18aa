// The board's signal chain with word-level chips in place of the real ones: the same
// drivers, controller and sample loop the Teensy runs, wired the way the board is, with
// the bus settings the Teensy programs (board_timing.hpp) realised in virtual time so
// the chip models check every data-sheet timing parameter on every frame. Used by the
// native tests, the simulator kernel and the virtual board.
#pragma once

#include "avc/app/sample_loop.hpp"
#include "avc/app/speed_tracker.hpp"
#include "avc/native/virtual_chips.hpp"
#include "avc/native/virtual_speed.hpp"
#include "board_timing.hpp"

namespace avc {
namespace native {

struct VirtualBoard {
    VirtualTime time;
    Ad7928Model adc_chip;
    Mcp4922Model dac_chip;
    VirtualSpiBus adc_bus{time, board::adc_bus_timing().frame, board::kLpspiInputSetupNs * 1000u};
    VirtualSpiBus dac_bus{time, board::dac_bus_timing().frame, board::kLpspiInputSetupNs * 1000u};
    LdacWire ldac{time, dac_chip};
    ManualClock clock{time};
    Ad7928 adc;
    Mcp4922 dac;
    Controller controller;
    SampleQueue queue;
    SampleLoop loop;
    // The speed inputs the simulator feeds, and the tracker the sample loop follows.
    VirtualTimebase timebase{time};
    VirtualEdgeCapture tach;
    VirtualCanBus can;
    SpeedTracker speed;
    SpeedInputs speed_inputs() { return SpeedInputs{&timebase, &tach, &can}; }
    uint64_t sample_period_ps = 50000000;  // 20 kHz until start()

    // Chips on their buses (chip select 0 on each), drivers brought up as at power-on,
    // controller unconfigured.
    void wire(uint8_t adc_channels = 8, float idle_input_v = 1.65f) {
        adc_bus.attach(0, &adc_chip);
        dac_bus.attach(0, &dac_chip);
        for (int ch = 0; ch < 8; ++ch) adc_chip.set_input(ch, idle_input_v);
        adc.init(adc_bus, 0, adc_channels, Ad7928Addressing::kExplicit);
        dac.init(dac_bus, 0, ldac, clock, false);
        dac.set_queue_to_latch_ps(board::dac_queue_to_latch_ps());
        controller.init();
    }

    void start(const SampleLoopConfig& cfg) {
        sample_period_ps = static_cast<uint64_t>(1.0e12 / static_cast<double>(cfg.fs_hz) + 0.5);
        loop.init(cfg, adc, dac, controller, clock, queue);
    }

    // One sample interrupt at its time: the timer fires every period, whatever the
    // previous sample's bus traffic took (a sample that ran long shows as late).
    void sample(uint64_t index) {
        time.advance_to_ps(index * sample_period_ps);
        tach.deliver(time.now_ps());
        can.deliver(time.now_ps());
        loop.on_sample(static_cast<uint32_t>(index));
    }

    uint32_t protocol_errors() const { return adc_chip.protocol_errors() + dac_chip.protocol_errors(); }
};

}  // namespace native
}  // namespace avc
