// Teensy 4.1 application: Arduino setup()/loop() around the portable sample loop and
// the device application (protocol, stream, SD log). Needs Teensyduino (PlatformIO env
// teensy41); everything it calls is built and tested natively. Code runs from ITCM and
// data sits in DTCM by Teensyduino's default, which is where the sample path and the
// controller state must be; the staged tables (2 x 132 KB) go to OCRAM (DMAMEM).
#include <Arduino.h>
#include <SPI.h>

#include "avc/app/device.hpp"
#include "avc/app/sample_loop.hpp"
#include "board_config.h"
#include "lpspi_bus.hpp"
#include "teensy41_hal.hpp"

#ifndef AVC_BUILD_ID
#define AVC_BUILD_ID "unknown"
#endif

namespace {

template <uint8_t Pin>
class FastPin final : public avc::hal::DigitalOut {
public:
    void write(bool high) override { digitalWriteFast(Pin, high ? HIGH : LOW); }
};

class TeensyBoardControl final : public avc::BoardControl {
public:
    TeensyBoardControl(avc::board::PitSampleTimer& timer, avc::SampleLoop& loop) : timer_(timer), loop_(loop) {}
    void stop_sampling() override { timer_.stop(); }
    bool start_sampling(float fs_hz) override {
        return timer_.start(static_cast<uint32_t>(fs_hz + 0.5f), avc::SampleLoop::handler, &loop_);
    }
    uint32_t uptime_ms() override { return millis(); }

private:
    avc::board::PitSampleTimer& timer_;
    avc::SampleLoop& loop_;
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
avc::Identifier identifier;
avc::Device device;
avc::board::UsbSerialLink usb_link;
avc::board::SdFileStore sd_store;
TeensyBoardControl board_control(sample_timer, sample_loop);

DMAMEM avc::PathTable staged_secondary;
DMAMEM avc::ScalarTable staged_transmissibility;
// 128 KB of log buffer: 240 ms of 20 kHz data at about 27 B per sample with block
// overhead (docs/ARCHITECTURE.md, design arithmetic, not measured on a card).
DMAMEM uint8_t log_buffer[1u << 17] __attribute__((aligned(32)));
uint8_t tx_buffer[1u << 15];

uint32_t prescale_bits(IMXRT_LPSPI_t& port) { return port.TCR & LPSPI_TCR_PRESCALE(7); }

}  // namespace

void setup() {
    Serial.begin(115200);  // USB CDC: the rate is ignored, the link runs at 480 Mbit/s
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
    sd_store.begin();  // without a card the log commands answer AVC_LINK_ERR_FILE
    // Unconfigured until the host uploads a configuration and a secondary path: the
    // loop acquires and streams, the DAC stays shut down.
    controller.init();
    avc_board_config_t board = avc::default_board_config();
    board.fs_hz = static_cast<float>(kSampleRateHz);
    board.adc_channels = kAdcChannels;
    sample_loop.init(avc::sample_loop_config(board), adc, dac, controller, cycle_clock, queue);
    const avc::DeviceParts parts{&sample_loop, &controller, &queue, &identifier, &adc, &usb_link, &sd_store,
                                 &board_control};
    const avc::DeviceBuffers buffers{&staged_secondary, &staged_transmissibility, log_buffer, sizeof(log_buffer),
                                     tx_buffer, sizeof(tx_buffer)};
    device.init(parts, buffers, avc::DeviceIdentity{"avc-firmware", AVC_BUILD_ID, "teensy41", 0}, board);
    board_control.start_sampling(board.fs_hz);
}

void loop() { device.poll(); }
