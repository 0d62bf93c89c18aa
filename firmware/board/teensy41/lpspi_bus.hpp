// Register-level LPSPI master for 16-bit frames (i.MX RT1062 reference manual, LPSPI
// chapter). Teensyduino's SPI library does the pin muxing, clock gating and the CCR
// dividers once (SPI.begin / beginTransaction); the per-sample path only writes TCR and
// TDR and reads RDR, with the hardware chip select toggling once per frame (CONT = 0).
// Needs no Teensyduino header, so CI compiles it with Debian's arm-none-eabi.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "avc/hal/hal.hpp"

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
static_assert(offsetof(LpspiRegisters, CCR) == 0x40, "LPSPI CCR offset");
static_assert(offsetof(LpspiRegisters, TCR) == 0x60, "LPSPI TCR offset");
static_assert(offsetof(LpspiRegisters, RSR) == 0x70, "LPSPI RSR offset");
static_assert(offsetof(LpspiRegisters, RDR) == 0x74, "LPSPI RDR offset");

constexpr uintptr_t kLpspi3Base = 0x4039C000u;  // Teensyduino SPI1
constexpr uintptr_t kLpspi4Base = 0x403A0000u;  // Teensyduino SPI

constexpr uint32_t kTcrCpol = 1u << 31;
constexpr uint32_t kTcrCpha = 1u << 30;
constexpr uint32_t tcr_pcs(uint32_t n) { return (n & 3u) << 24; }
constexpr uint32_t tcr_framesz(uint32_t bits) { return (bits - 1u) & 0xFFFu; }
constexpr uint32_t kRsrRxEmpty = 1u << 1;

class LpspiBus final : public hal::SpiBus {
public:
    // mode: SPI mode 0..3. prescale_bits: TCR PRESCALE as set up by beginTransaction.
    void init(uintptr_t base, uint8_t mode, uint32_t prescale_bits);
    void transfer16(uint8_t chip_select, const uint16_t* out, uint16_t* in, uint32_t frames) override;
    uint32_t frames() const { return frames_; }

private:
    // Frames kept in flight: below the 16-word FIFOs, leaving room for the TCR command.
    static constexpr uint32_t kInFlight = 8;
    LpspiRegisters* regs_ = nullptr;
    uint32_t tcr_base_ = 0;
    uint32_t frames_ = 0;
};

// The Cortex-M7 DWT cycle counter (600 MHz on the Teensy 4.1).
class DwtClock final : public hal::Clock {
public:
    void init();
    uint32_t cycles() override { return *reinterpret_cast<volatile uint32_t*>(0xE0001004u); }
    uint32_t cycles_per_second() const override { return 600000000u; }
};

}  // namespace board
}  // namespace avc
