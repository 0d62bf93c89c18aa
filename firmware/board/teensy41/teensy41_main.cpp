// Teensy 4.1 application: Arduino setup()/loop() around the portable sample loop.
// Needs Teensyduino (PlatformIO env teensy41); everything it calls is built and tested
// natively. Code runs from ITCM and data sits in DTCM by Teensyduino's default, which is
// where the sample path and the controller state must be.
#include <Arduino.h>
#include <SPI.h>

#include "avc/app/sample_loop.hpp"
#include "board_config.h"
#include "lpspi_bus.hpp"
#include "teensy41_hal.hpp"

namespace {

template <uint8_t Pin>
class FastPin final : public avc::hal::DigitalOut {
public:
    void write(bool high) override { digitalWriteFast(Pin, high ? HIGH : LOW); }
};

avc::board::LpspiBus adc_bus;
avc::board::LpspiBus dac_bus;
avc::board::DwtClock cycle_clock;
avc::board::PitSampleTimer sample_timer(cycle_clock, avc::board::kSampleTimerPriority);
FastPin<avc::board::kDacLdacPin> ldac;
avc::Ad7928 adc;
avc::Mcp4922 dac;
avc::Controller controller;
avc::SampleQueue queue;
avc::SampleLoop sample_loop;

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
    sample_timer.start(kSampleRateHz, avc::SampleLoop::handler, &sample_loop);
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
