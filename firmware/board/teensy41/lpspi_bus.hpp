// Register-level LPSPI master for 16-bit frames (i.MX RT1060 reference manual, LPSPI
// chapter). Teensyduino's SPI library does the pin muxing and clock gating (SPI.begin);
// init() then programs CFGR1 and CCR from the chip's timing (board_timing.hpp), and the
// per-sample path only writes TCR and TDR and reads RDR and SR, with the hardware chip
// select pulsed once per frame (CONT = 0). Every wait has a bound in DWT cycles: a bus
// that stalls costs one failed transfer (counted, FIFOs flushed), never a hung interrupt.
// Needs no Teensyduino header, so CI compiles it with Debian's arm-none-eabi.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "avc/hal/hal.hpp"
#include "lpspi_timing.hpp"

namespace avc {
namespace board {

struct LpspiRegisters {
    const uint32_t VERID;
    const uint32_t PARAM;
    const uint32_t reserved0[2];
    volatile uint32_t CR;
    volatile uint32_t SR;
    volatile uint32_t IER;
    volatile uint32_t DER;
    volatile uint32_t CFGR0;
    volatile uint32_t CFGR1;
    const uint32_t reserved1[2];
    volatile uint32_t DMR0;
    volatile uint32_t DMR1;
    const uint32_t reserved2[2];
    volatile uint32_t CCR;
    const uint32_t reserved3[5];
    volatile uint32_t FCR;
    volatile uint32_t FSR;
    volatile uint32_t TCR;
    volatile uint32_t TDR;
    const uint32_t reserved4[2];
    volatile uint32_t RSR;
    volatile uint32_t RDR;
};
static_assert(offsetof(LpspiRegisters, CR) == 0x10, "LPSPI CR offset");
static_assert(offsetof(LpspiRegisters, SR) == 0x14, "LPSPI SR offset");
static_assert(offsetof(LpspiRegisters, CFGR1) == 0x24, "LPSPI CFGR1 offset");
static_assert(offsetof(LpspiRegisters, CCR) == 0x40, "LPSPI CCR offset");
static_assert(offsetof(LpspiRegisters, TCR) == 0x60, "LPSPI TCR offset");
static_assert(offsetof(LpspiRegisters, RSR) == 0x70, "LPSPI RSR offset");
static_assert(offsetof(LpspiRegisters, RDR) == 0x74, "LPSPI RDR offset");

constexpr uintptr_t kLpspi3Base = 0x4039C000u;  // Teensyduino SPI1
constexpr uintptr_t kLpspi4Base = 0x403A0000u;  // Teensyduino SPI

// Bits as in imxrt.h (LPSPI_CR_*, LPSPI_SR_*, LPSPI_CFGR1_*, LPSPI_TCR_*, LPSPI_RSR_*).
constexpr uint32_t kCrMen = 1u << 0;
constexpr uint32_t kCrRtf = 1u << 8;
constexpr uint32_t kCrRrf = 1u << 9;
constexpr uint32_t kSrMbf = 1u << 24;
constexpr uint32_t kCfgr1Master = 1u << 0;
constexpr uint32_t kCfgr1Sample = 1u << 1;
constexpr uint32_t kTcrCpol = 1u << 31;
constexpr uint32_t kTcrCpha = 1u << 30;
constexpr uint32_t tcr_prescale(uint32_t p) { return (p & 7u) << 27; }
constexpr uint32_t tcr_pcs(uint32_t n) { return (n & 3u) << 24; }
constexpr uint32_t tcr_framesz(uint32_t bits) { return (bits - 1u) & 0xFFFu; }
constexpr uint32_t kTcrRxmsk = 1u << 19;  // LPSPI_TCR_RXMSK: received words are not stored
constexpr uint32_t kRsrRxEmpty = 1u << 1;
constexpr uint32_t kFsrTxCountMask = 0x1Fu;  // LPSPI_FSR_TXCOUNT: words in the transmit FIFO

class LpspiBus final : public hal::SpiBus {
public:
    // Programs CFGR1 (master, delayed-edge sampling) and CCR from timing (the module is
    // disabled while CCR changes, as the reference manual requires); clock bounds waits.
    void init(uintptr_t base, const LpspiTiming& timing, hal::Clock& clock);
    bool transfer16(uint8_t chip_select, const uint16_t* out, uint16_t* in, uint32_t frames) override;
    // The FIFO form: the command and up to 15 words into the 16-entry transmit FIFO
    // (FSL_FEATURE_LPSPI_FIFO_SIZE 16 on the RT1062), the results into the 16-entry receive
    // FIFO (or none with RXMSK when read is false); the module sends them on its own.
    bool start16(uint8_t chip_select, const uint16_t* out, uint32_t frames, bool read) override;
    bool finish16(uint16_t* in) override;
    uint32_t frames() const { return frames_; }
    uint32_t timeouts() const { return timeouts_; }

private:
    bool wait_until_done(uint32_t start, uint32_t budget);
    // One received word into in[index] (in may be null); false past the budget.
    bool receive(uint16_t* in, uint32_t index, uint32_t start, uint32_t budget);
    // The end of every transfer: the module idle, or the stall flushed and counted.
    bool complete(bool ok, uint32_t frames, uint32_t start, uint32_t budget);
    void flush_after_stall();
    // Frames kept in flight: below the 16-word FIFOs, leaving room for the TCR command.
    static constexpr uint32_t kInFlight = 8;
    LpspiRegisters* regs_ = nullptr;
    hal::Clock* clock_ = nullptr;
    uint32_t tcr_base_ = 0;
    uint32_t budget_per_frame_ = 0;  // cycles: twice a frame's period
    uint32_t budget_fixed_ = 0;      // cycles: 2 us for FIFO latency and an interrupt above us
    uint32_t frames_ = 0;
    uint32_t timeouts_ = 0;
    // The transfer start16 left in flight: its start (cycles), frames, and whether its
    // words come back.
    uint32_t queued_start_ = 0;
    uint32_t queued_frames_ = 0;
    bool queued_read_ = false;
};

// The Cortex-M7 DWT cycle counter; cpu_hz is F_CPU_ACTUAL (the board's real clock).
class DwtClock final : public hal::Clock {
public:
    void init(uint32_t cpu_hz);
    uint32_t cycles() override { return *reinterpret_cast<volatile uint32_t*>(0xE0001004u); }
    uint32_t cycles_per_second() const override { return hz_; }
    void delay_ns(uint32_t ns) override;

private:
    uint32_t hz_ = 600000000u;
};

}  // namespace board
}  // namespace avc
