// The board's signal chain with word-level chips in place of the real ones: the same
// drivers, controller and sample loop the Teensy runs, wired the way the board is.
// Used by the native tests and the simulator kernel (and the virtual board to come).
#pragma once

#include "avc/app/sample_loop.hpp"
#include "avc/native/virtual_chips.hpp"

namespace avc {
namespace native {

struct VirtualBoard {
    Ad7928Model adc_chip;
    Mcp4922Model dac_chip;
    VirtualSpiBus adc_bus;
    VirtualSpiBus dac_bus;
    LdacWire ldac{dac_chip};
    ManualClock clock;
    Ad7928 adc;
    Mcp4922 dac;
    Controller controller;
    SampleQueue queue;
    SampleLoop loop;

    // Chips on their buses (chip select 0 on each), drivers brought up as at power-on,
    // controller unconfigured.
    void wire(uint8_t adc_channels = 8, float idle_input_v = 1.65f) {
        adc_bus.attach(0, &adc_chip);
        dac_bus.attach(0, &dac_chip);
        for (int ch = 0; ch < 8; ++ch) adc_chip.set_input(ch, idle_input_v);
        adc.init(adc_bus, 0, adc_channels, Ad7928Addressing::kExplicit);
        dac.init(dac_bus, 0, ldac, false);
        controller.init();
    }

    void start(const SampleLoopConfig& cfg) { loop.init(cfg, adc, dac, controller, clock, queue); }
};

}  // namespace native
}  // namespace avc
