// Teensy 4.1 application: Arduino setup()/loop() around the portable sample loop and
// the device application (protocol, stream, SD log). Needs Teensyduino (PlatformIO env
// teensy41); everything it calls is built and tested natively. Code runs from ITCM and
// data sits in DTCM by Teensyduino's default, which is where the sample path and the
// controller state must be; the staged tables (2 x 132 KB), the log buffer and the link's
// transmit ring go to OCRAM (DMAMEM).
#include <Arduino.h>
#include <SPI.h>

#include "avc/app/device.hpp"
#include "avc/app/sample_loop.hpp"
#include "avc/app/speed_tracker.hpp"
#include "board_config.h"
#include "board_timing.hpp"
#include "flexcan_bus.hpp"
#include "gpt_capture.hpp"
#include "lpspi_bus.hpp"
#include "teensy41_hal.hpp"

#ifndef AVC_BUILD_ID
#define AVC_BUILD_ID ""
#endif

namespace {

// PlatformIO passes AVC_BUILD_ID from the environment; unset, it arrives empty.
const char* build_id() { return AVC_BUILD_ID[0] != '\0' ? AVC_BUILD_ID : "unknown"; }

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
        const uint32_t rate = static_cast<uint32_t>(fs_hz + 0.5f);
        if (static_cast<float>(rate) != fs_hz) return false;  // the PIT makes whole-hertz rates only
        return timer_.start(rate, avc::SampleLoop::handler, &loop_);
    }
    uint32_t uptime_ms() override { return millis(); }
    // Cycle counter and microseconds at a moment set by the host's request: jitter of the
    // USB timing at nanosecond resolution, mixed (the log nonce needs uniqueness, not secrecy).
    uint32_t random32() override { return ARM_DWT_CYCCNT ^ (micros() << 11) ^ (millis() << 23); }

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
avc::board::GptTimebase gpt_timebase;
avc::board::GptEdgeCapture tach_capture;
avc::board::FlexCanBus can_bus;
avc::SpeedTracker speed_tracker;
TeensyBoardControl board_control(sample_timer, sample_loop);

DMAMEM avc::PathTable staged_secondary;
DMAMEM avc::ScalarTable staged_transmissibility;
// 128 KB of log buffer: 240 ms of 20 kHz data at about 27 B per sample with block
// overhead (docs/ARCHITECTURE.md, design arithmetic, not measured on a card).
DMAMEM uint8_t log_buffer[1u << 17] __attribute__((aligned(32)));
// The link's transmit ring is the main loop's only: OCRAM too, so that DTCM keeps room
// for the stack (DTCM holds data, bss and the stack in the banks ITCM leaves; with 4 ITCM
// banks that is 384 KB, and the main loop's deepest request path needs about 10 KB).
DMAMEM uint8_t tx_buffer[1u << 15];

// A wiring error in board_config.h: say so on USB serial for ever, drive nothing.
[[noreturn]] void halt(const char* what) {
    for (;;) {
        Serial.print("avc board: ");
        Serial.println(what);
        delay(1000);
    }
}

// The pins of board_config.h on one LPSPI; the chip select's PCS index (setCS returns
// the PCS bit mask, 1 << index, or 0 when the pin is not a chip select of this LPSPI).
uint8_t route_pins(SPIClass& spi, uint8_t sck, uint8_t miso, uint8_t mosi, uint8_t cs, const char* bus) {
    if (!spi.pinIsSCK(sck) || !spi.pinIsMISO(miso) || !spi.pinIsMOSI(mosi)) halt(bus);
    spi.setSCK(sck);
    spi.setMISO(miso);
    spi.setMOSI(mosi);
    spi.begin();
    const uint8_t mask = spi.setCS(cs);
    if (mask == 0) halt(bus);
    return static_cast<uint8_t>(__builtin_ctz(mask));
}

void gpt2_isr() { tach_capture.on_interrupt(); }
void can1_isr() { can_bus.on_interrupt(); }

// GPT2: the timebase (free-running at 24 MHz) and the tachometer's capture on pin 15.
void start_timebase_and_tachometer() {
    using namespace avc::board;
    static_assert(kTachPin == 15, "the routing below is GPT2_CAPTURE1 on pin 15 (pad GPIO_AD_B1_03)");
    CCM_CCGR0 |= CCM_CCGR0_GPT2_BUS(CCM_CCGR_ON) | CCM_CCGR0_GPT2_SERIAL(CCM_CCGR_ON);
    IOMUXC_GPR_GPR5 &= ~IOMUXC_GPR_GPR5_GPT2_CAPIN1_SEL;  // capture 1 from the pad, not the ENET timer
    IOMUXC_SW_MUX_CTL_PAD_GPIO_AD_B1_03 = 8;               // ALT8: GPT2_CAPTURE1
    IOMUXC_GPT2_IPP_IND_CAPIN1_SELECT_INPUT = 1;           // daisy: from GPIO_AD_B1_03
    // Hysteresis against a slow or noisy tachometer edge; a 100 k pull-up for an
    // open-collector sensor.
    IOMUXC_SW_PAD_CTL_PAD_GPIO_AD_B1_03 = IOMUXC_PAD_HYS | IOMUXC_PAD_PKE | IOMUXC_PAD_PUE | IOMUXC_PAD_PUS(2);
    GptRegisters* gpt = reinterpret_cast<GptRegisters*>(kGpt2Base);
    if (!gpt_start(gpt)) halt("GPT2 did not leave reset");
    // Every speed is measured in its ticks: check they come at 24 MHz against the CPU's.
    const uint32_t cycles0 = ARM_DWT_CYCCNT;
    const uint32_t ticks0 = gpt->CNT;
    while (ARM_DWT_CYCCNT - cycles0 < F_CPU_ACTUAL / 1000u) {
    }
    const uint32_t ticks = gpt->CNT - ticks0;  // 24000 in 1 ms
    if (ticks < 23760u || ticks > 24240u) halt("GPT2 does not count at 24 MHz: check perclk (CCM_CSCMR1)");
    gpt_timebase.attach(gpt);
    tach_capture.attach(gpt);
    attachInterruptVector(IRQ_GPT2, gpt2_isr);
    NVIC_SET_PRIORITY(IRQ_GPT2, kSpeedIrqPriority);
    NVIC_ENABLE_IRQ(IRQ_GPT2);
}

// FlexCAN1 on pins 22 and 23 with its clock root at the 24 MHz oscillator; the controller
// itself starts when the board's speed source is CAN (SpeedTracker::init).
void prepare_can() {
    using namespace avc::board;
    static_assert(kCanTxPin == 22 && kCanRxPin == 23, "the routing below is FlexCAN1 on pads GPIO_AD_B1_08/09");
    // The clock root changes only while the module's clock is gated off.
    CCM_CCGR0 &= ~(CCM_CCGR0_CAN1(CCM_CCGR_ON) | CCM_CCGR0_CAN1_SERIAL(CCM_CCGR_ON));
    CCM_CSCMR2 = (CCM_CSCMR2 & ~(CCM_CSCMR2_CAN_CLK_SEL(3) | CCM_CSCMR2_CAN_CLK_PODF(0x3F))) |
                 CCM_CSCMR2_CAN_CLK_SEL(1) | CCM_CSCMR2_CAN_CLK_PODF(0);
    CCM_CCGR0 |= CCM_CCGR0_CAN1(CCM_CCGR_ON) | CCM_CCGR0_CAN1_SERIAL(CCM_CCGR_ON);
    IOMUXC_SW_MUX_CTL_PAD_GPIO_AD_B1_08 = 0x12;  // ALT2 FLEXCAN1_TX, SION
    IOMUXC_SW_PAD_CTL_PAD_GPIO_AD_B1_08 = 0x10B0;
    IOMUXC_SW_MUX_CTL_PAD_GPIO_AD_B1_09 = 0x12;  // ALT2 FLEXCAN1_RX, SION
    IOMUXC_SW_PAD_CTL_PAD_GPIO_AD_B1_09 = 0x10B0;
    IOMUXC_FLEXCAN1_RX_SELECT_INPUT = 2;           // daisy: from GPIO_AD_B1_09
    can_bus.attach(reinterpret_cast<FlexCanRegisters*>(kFlexCan1Base), &gpt_timebase, &cycle_clock);
    attachInterruptVector(IRQ_CAN1, can1_isr);
    NVIC_SET_PRIORITY(IRQ_CAN1, kSpeedIrqPriority);
    NVIC_ENABLE_IRQ(IRQ_CAN1);
}

// Every bus timing was computed for kLpspiClockHz: LPSPI_CLK_SEL 1 (PLL3 PFD0), PODF 2
// (divide by 3), PFD0_FRAC 12 (480 MHz x 18 / 12 = 720 MHz). Another core version that
// set another clock would scale every timing silently; refuse to run instead.
void check_lpspi_clock() {
    const uint32_t select = CCM_CBCMR & (CCM_CBCMR_LPSPI_CLK_SEL_MASK | CCM_CBCMR_LPSPI_PODF_MASK);
    const uint32_t pfd0_frac = CCM_ANALOG_PFD_480 & 0x3Fu;
    static_assert(avc::board::kLpspiClockHz == 480000000ull * 18u / 12u / 3u, "clock arithmetic");
    if (select != (CCM_CBCMR_LPSPI_CLK_SEL(1) | CCM_CBCMR_LPSPI_PODF(2)) || pfd0_frac != 12u) {
        halt("the LPSPI clock is not PLL3 PFD0 / 3 = 240 MHz (board_config.h kLpspiClockHz)");
    }
}

}  // namespace

void setup() {
    Serial.begin(115200);  // USB CDC: the rate is ignored, the link runs at 480 Mbit/s
    using namespace avc::board;
    cycle_clock.init(F_CPU_ACTUAL);
    // Teensyduino routes the pins and gates the clocks; the bus settings are our own,
    // from the chips' data-sheet needs (board_timing.hpp), and so is the fast path.
    const uint8_t adc_pcs = route_pins(SPI, kAdcSckPin, kAdcMisoPin, kAdcMosiPin, kAdcCsPin,
                                       "board_config.h: the AD7928 pins are not LPSPI4 (SPI) pins");
    const uint8_t dac_pcs = route_pins(SPI1, kDacSckPin, kDacMisoPin, kDacMosiPin, kDacCsPin,
                                       "board_config.h: the MCP4922 pins are not LPSPI3 (SPI1) pins");
    check_lpspi_clock();
    const LpspiTiming adc_timing = adc_bus_timing();
    const LpspiTiming dac_timing = dac_bus_timing();
    if (!adc_timing.ok || !dac_timing.ok) halt("no LPSPI setting meets the chips' timing at this clock");
    pinMode(kDacLdacPin, OUTPUT);
    digitalWriteFast(kDacLdacPin, HIGH);
    adc_bus.init(kLpspi4Base, adc_timing, cycle_clock);
    dac_bus.init(kLpspi3Base, dac_timing, cycle_clock);
    adc.init(adc_bus, adc_pcs, kAdcChannels, avc::Ad7928Addressing::kExplicit);
    dac.init(dac_bus, dac_pcs, ldac, cycle_clock, kDacBuffered);
    dac.set_queue_to_latch_ps(dac_queue_to_latch_ps());
    sd_store.begin();  // without a card the log commands answer AVC_LINK_ERR_FILE
    start_timebase_and_tachometer();
    prepare_can();
    // Unconfigured until the host uploads a configuration and a secondary path: the
    // loop acquires and streams, the DAC stays shut down.
    controller.init();
    avc_board_config_t board = avc::default_board_config();
    board.fs_hz = static_cast<float>(kSampleRateHz);
    board.adc_channels = kAdcChannels;
    sample_loop.init(avc::sample_loop_config(board), adc, dac, controller, cycle_clock, queue);
    const avc::DeviceParts parts{&sample_loop,  &controller, &queue,         &identifier,
                                 &adc,          &usb_link,   &sd_store,      &board_control,
                                 &speed_tracker, avc::SpeedInputs{&gpt_timebase, &tach_capture, &can_bus}};
    const avc::DeviceBuffers buffers{&staged_secondary, &staged_transmissibility, log_buffer, sizeof(log_buffer),
                                     tx_buffer, sizeof(tx_buffer)};
    if (!device.init(parts, buffers, avc::DeviceIdentity{"avc-firmware", build_id(), "teensy41", 0}, board)) {
        halt("the transmit ring is not a power of two of at least 8 KiB, or the speed source did not start");
    }
    if (!board_control.start_sampling(board.fs_hz)) halt("the sample timer cannot run at kSampleRateHz");
}

void loop() { device.poll(); }
