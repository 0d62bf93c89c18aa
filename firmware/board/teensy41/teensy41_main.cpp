// Teensy 4.1 application: Arduino setup()/loop() around the portable sample loop.
// Needs Teensyduino (PlatformIO env teensy41); everything it calls is built and tested
// natively. Code runs from ITCM and data sits in DTCM by Teensyduino's default, which is
// where the sample path and the controller state must be.
#include <Arduino.h>
#include <IntervalTimer.h>
#include <SPI.h>

#include "avc/app/sample_loop.hpp"
#include "board_config.h"
#include "lpspi_bus.hpp"

namespace {

template <uint8_t Pin>
class FastPin final : public avc::hal::DigitalOut {
public:
    void write(bool high) override { digitalWriteFast(Pin, high ? HIGH : LOW); }
};

IntervalTimer sample_timer;
avc::board::LpspiBus adc_bus;
avc::board::LpspiBus dac_bus;
avc::board::DwtClock cycle_clock;
FastPin<avc::board::kDacLdacPin> ldac;
avc::Ad7928 adc;
avc::Mcp4922 dac;
avc::Controller controller;
avc::SampleQueue queue;
avc::SampleLoop sample_loop;

uint32_t period_cycles = 0;
uint32_t next_due = 0;
uint32_t tick = 0;

// Ticks come from elapsed cycles, so an interrupt that was never serviced shows up as
// a gap in the tick sequence (the PIT does not queue missed periods).
void on_sample_timer() {
    const uint32_t now = cycle_clock.cycles();
    uint32_t periods = 1;
    if (tick != 0 || next_due != 0) {
        const int32_t late = static_cast<int32_t>(now - next_due);
        if (late > static_cast<int32_t>(period_cycles / 2)) periods += static_cast<uint32_t>(late) / period_cycles;
    }
    tick += periods;
    next_due += periods * period_cycles;
    sample_loop.on_sample(tick);
}

uint32_t prescale_bits(IMXRT_LPSPI_t& port) { return port.TCR & LPSPI_TCR_PRESCALE(7); }

}  // namespace

void setup() {
    Serial.begin(115200);
    using namespace avc::board;
    // Teensyduino sets up pins, clock gates and dividers; the fast path is register level.
    SPI.begin();
    SPI.beginTransaction(SPISettings(kAdcSpiHz, MSBFIRST, SPI_MODE2));
    SPI.setCS(kAdcCsPin);
    SPI1.begin();
    SPI1.beginTransaction(SPISettings(kDacSpiHz, MSBFIRST, SPI_MODE0));
    SPI1.setCS(kDacCsPin);
    pinMode(kDacLdacPin, OUTPUT);
    digitalWriteFast(kDacLdacPin, HIGH);
    cycle_clock.init();
    adc_bus.init(kLpspi4Base, kAdcSpiMode, prescale_bits(IMXRT_LPSPI4_S));
    dac_bus.init(kLpspi3Base, kDacSpiMode, prescale_bits(IMXRT_LPSPI3_S));
    adc.init(adc_bus, 0, kAdcChannels, avc::Ad7928Addressing::kExplicit);
    dac.init(dac_bus, 0, ldac, kDacBuffered);
    // Unconfigured until the host uploads a configuration and a secondary path: the
    // loop acquires and reports, the DAC stays shut down.
    controller.init();
    avc::SampleLoopConfig cfg;
    cfg.fs_hz = static_cast<float>(kSampleRateHz);
    cfg.adc_channels = kAdcChannels;
    sample_loop.init(cfg, adc, dac, controller, cycle_clock, queue);
    period_cycles = F_CPU_ACTUAL / kSampleRateHz;
    next_due = cycle_clock.cycles() + period_cycles;
    sample_timer.priority(kSampleTimerPriority);
    sample_timer.begin(on_sample_timer, 1.0e6f / static_cast<float>(kSampleRateHz));
}

void loop() {
    static uint32_t drained = 0;
    static elapsedMillis since_report;
    avc::SampleRecord record;
    while (queue.pop(record)) ++drained;
    if (since_report >= 1000 && Serial.availableForWrite() > 160) {
        since_report = 0;
        const avc::SampleLoopStatus& s = sample_loop.status();
        // Never block control on the host: skip the report when USB is backed up.
        Serial.printf("samples %lu missed %lu late %lu cycles last %lu max %lu flagged %lu id_errors %lu dropped %lu\n",
                      static_cast<unsigned long>(s.samples), static_cast<unsigned long>(s.missed_ticks),
                      static_cast<unsigned long>(s.late_samples), static_cast<unsigned long>(s.last_cycles),
                      static_cast<unsigned long>(s.max_cycles), static_cast<unsigned long>(s.flagged_samples),
                      static_cast<unsigned long>(adc.id_errors()), static_cast<unsigned long>(queue.dropped()));
    }
}
