// GPT2 of the i.MX RT1062 as the board's timebase and tachometer capture (reference
// manual, GPT chapter): a free-running 32-bit counter at the 24 MHz peripheral clock
// (Teensyduino's startup selects the 24 MHz oscillator for perclk), and input capture 1
// latching the counter at each rising edge on GPT2_CAPTURE1, pad GPIO_AD_B1_03 (Teensy
// pin 15, ALT8). The capture interrupt only moves the latched value into a ring; the
// sample interrupt takes the stamps from there (SpeedTracker). The stamp is the
// hardware's, so the interrupt's own latency does not move it. Needs no Teensyduino
// header; teensy41_main.cpp gates the clock, routes the pad and installs the vector.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "avc/hal/hal.hpp"
#include "isr_ring.hpp"

namespace avc {
namespace board {

struct GptRegisters {
    volatile uint32_t CR;
    volatile uint32_t PR;
    volatile uint32_t SR;
    volatile uint32_t IR;
    volatile uint32_t OCR1;
    volatile uint32_t OCR2;
    volatile uint32_t OCR3;
    volatile uint32_t ICR1;
    volatile uint32_t ICR2;
    volatile uint32_t CNT;
};
static_assert(offsetof(GptRegisters, SR) == 0x08, "GPT SR offset");
static_assert(offsetof(GptRegisters, ICR1) == 0x1C, "GPT ICR1 offset");
static_assert(offsetof(GptRegisters, CNT) == 0x24, "GPT CNT offset");

constexpr uintptr_t kGpt2Base = 0x401F0000u;  // imxrt.h IMXRT_GPT2_ADDRESS
constexpr uint32_t kGptClockHz = 24000000u;   // perclk: the 24 MHz oscillator

// Bits as in imxrt.h (GPT_CR_*, GPT_SR_*, GPT_IR_*).
constexpr uint32_t kGptCrEn = 1u << 0;
constexpr uint32_t kGptCrEnmod = 1u << 1;
constexpr uint32_t kGptCrFrr = 1u << 9;
constexpr uint32_t kGptCrSwr = 1u << 15;
constexpr uint32_t gpt_cr_clksrc(uint32_t n) { return (n & 7u) << 6; }
constexpr uint32_t gpt_cr_im1(uint32_t n) { return (n & 3u) << 16; }
// CLKSRC 1, the "peripheral clock": on the RT1062 that is perclk_clk_root, which
// Teensyduino's startup sets to the 24 MHz oscillator (as for the PIT). teensy41_main.cpp
// measures the rate against the CPU's cycle counter at start-up and refuses to run on
// another one, since every speed would be off by the ratio.
constexpr uint32_t kGptClockPeripheral = 1;
constexpr uint32_t kGptCaptureRising = 1;    // IM1 1: rising edges
constexpr uint32_t kGptSrIf1 = 1u << 3;
constexpr uint32_t kGptSrAll = 0x3Fu;
constexpr uint32_t kGptIrIf1ie = 1u << 3;

// Reset and start the counter: free-running from 0 at perclk, no prescaler. A bounded
// wait for the reset; false if it never completes.
bool gpt_start(GptRegisters* regs);

class GptTimebase final : public hal::Timebase {
public:
    void attach(GptRegisters* regs) { regs_ = regs; }
    uint32_t now() override { return regs_->CNT; }
    uint32_t hz() const override { return kGptClockHz; }

private:
    GptRegisters* regs_ = nullptr;
};

class GptEdgeCapture final : public hal::EdgeCapture {
public:
    static constexpr uint32_t kRingEntries = 64;  // 6.4 ms of a 10 kHz pulse train
    void attach(GptRegisters* regs) { regs_ = regs; }
    // Arms capture 1 on rising edges and its interrupt (the counter already runs).
    bool start() override;
    bool pop(uint32_t* ticks) override { return ring_.pop(ticks); }
    uint32_t dropped() override { return ring_.dropped(); }
    // The GPT2 interrupt: a latched edge into the ring (flag cleared by writing 1).
    void on_interrupt();

private:
    GptRegisters* regs_ = nullptr;
    IsrRing<uint32_t, kRingEntries> ring_;
};

}  // namespace board
}  // namespace avc
