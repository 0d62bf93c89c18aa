// FlexCAN1 of the i.MX RT1062 as a classic CAN 2.0 receiver (reference manual, FlexCAN
// chapter), on pads GPIO_AD_B1_08 (TX, Teensy pin 22) and GPIO_AD_B1_09 (RX, pin 23)
// through the board's transceiver. Legacy mailbox mode with 16 message buffers: MB0-3
// receive standard frames and MB4-7 extended ones, every identifier accepted (individual
// masks 0); the board never transmits (MB8-15 inactive) but acknowledges as any node
// does. The receive interrupt copies each full mailbox, stamped with the timebase, into
// a ring the sample interrupt reads; error interrupts count bus errors.
//
// Bit timing: the CAN clock root at the 24 MHz oscillator (CSCMR2 CAN_CLK_SEL 1, PODF 0),
// 12 time quanta per bit (sync 1 + propagation 3 + phase 1 5 + phase 2 3, resynchronisation
// jump width 2), sample point 75 %; PRESDIV = 24 MHz / (12 x bitrate) - 1, exact for
// 125 k, 250 k, 500 k and 1 Mbit/s. Needs no Teensyduino header; teensy41_main.cpp gates
// the clocks, routes the pads and installs the vector.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "avc/hal/hal.hpp"
#include "isr_ring.hpp"

namespace avc {
namespace board {

struct FlexCanMailbox {
    volatile uint32_t CS;
    volatile uint32_t ID;
    volatile uint32_t WORD0;
    volatile uint32_t WORD1;
};

struct FlexCanRegisters {
    volatile uint32_t MCR;       // 0x000
    volatile uint32_t CTRL1;     // 0x004
    volatile uint32_t TIMER;     // 0x008
    uint32_t reserved0;
    volatile uint32_t RXMGMASK;  // 0x010
    volatile uint32_t RX14MASK;
    volatile uint32_t RX15MASK;
    volatile uint32_t ECR;       // 0x01C
    volatile uint32_t ESR1;      // 0x020
    volatile uint32_t IMASK2;
    volatile uint32_t IMASK1;    // 0x028
    volatile uint32_t IFLAG2;
    volatile uint32_t IFLAG1;    // 0x030
    volatile uint32_t CTRL2;     // 0x034
    volatile uint32_t ESR2;
    uint32_t reserved1[2];
    volatile uint32_t CRCR;      // 0x044
    volatile uint32_t RXFGMASK;  // 0x048
    volatile uint32_t RXFIR;
    uint32_t reserved2[12];
    FlexCanMailbox MB[64];       // 0x080
    uint32_t reserved3[256];
    volatile uint32_t RXIMR[64];  // 0x880
};
static_assert(offsetof(FlexCanRegisters, IFLAG1) == 0x30, "FlexCAN IFLAG1 offset");
static_assert(offsetof(FlexCanRegisters, RXFGMASK) == 0x48, "FlexCAN RXFGMASK offset");
static_assert(offsetof(FlexCanRegisters, MB) == 0x80, "FlexCAN MB offset");
static_assert(offsetof(FlexCanRegisters, RXIMR) == 0x880, "FlexCAN RXIMR offset");

constexpr uintptr_t kFlexCan1Base = 0x401D0000u;  // imxrt.h IMXRT_FLEXCAN1_ADDRESS
constexpr uint32_t kCanClockHz = 24000000u;

// MCR
constexpr uint32_t kMcrMdis = 1u << 31;
constexpr uint32_t kMcrFrz = 1u << 30;
constexpr uint32_t kMcrFen = 1u << 29;
constexpr uint32_t kMcrHalt = 1u << 28;
constexpr uint32_t kMcrNotRdy = 1u << 27;
constexpr uint32_t kMcrSoftRst = 1u << 25;
constexpr uint32_t kMcrFrzAck = 1u << 24;
constexpr uint32_t kMcrLpmAck = 1u << 20;
constexpr uint32_t kMcrSrxDis = 1u << 17;
constexpr uint32_t kMcrIrmq = 1u << 16;
constexpr uint32_t kMcrDma = 1u << 15;
constexpr uint32_t kMcrFdEn = 1u << 11;
constexpr uint32_t kMcrMaxmbMask = 0x7Fu;
// CTRL1
constexpr uint32_t ctrl1_presdiv(uint32_t n) { return (n & 0xFFu) << 24; }
constexpr uint32_t ctrl1_rjw(uint32_t n) { return (n & 3u) << 22; }
constexpr uint32_t ctrl1_pseg1(uint32_t n) { return (n & 7u) << 19; }
constexpr uint32_t ctrl1_pseg2(uint32_t n) { return (n & 7u) << 16; }
constexpr uint32_t ctrl1_propseg(uint32_t n) { return n & 7u; }
constexpr uint32_t kCtrl1ErrMsk = 1u << 14;
// ESR1: the error flags (stuff, form, CRC, acknowledge, bit 0, bit 1) and the interrupt
constexpr uint32_t kEsr1ErrInt = 1u << 1;
constexpr uint32_t kEsr1Errors = 0xFC00u;
// Message buffer control and status
constexpr uint32_t mb_code(uint32_t cs) { return (cs >> 24) & 0xFu; }
constexpr uint32_t mb_cs_code(uint32_t code) { return (code & 0xFu) << 24; }
constexpr uint32_t kMbCodeRxEmpty = 4;
constexpr uint32_t kMbCodeRxFull = 2;
constexpr uint32_t kMbCodeRxOverrun = 6;
constexpr uint32_t kMbCodeTxInactive = 8;
constexpr uint32_t kMbCsIde = 1u << 21;
constexpr uint32_t kMbCsSrr = 1u << 22;
constexpr uint32_t kMbCsRtr = 1u << 20;

constexpr uint32_t kMailboxes = 16;
constexpr uint32_t kRxMailboxes = 8;  // MB0-3 standard, MB4-7 extended

// CTRL1 for a bitrate at the 24 MHz CAN clock, 12 quanta per bit; 0 if it cannot be made.
constexpr uint32_t flexcan_ctrl1(uint32_t bitrate) {
    return bitrate == 0 || kCanClockHz % (12u * bitrate) != 0 || kCanClockHz / (12u * bitrate) > 256u
               ? 0u
               : ctrl1_presdiv(kCanClockHz / (12u * bitrate) - 1u) | ctrl1_rjw(1) | ctrl1_pseg1(4) |
                     ctrl1_pseg2(2) | ctrl1_propseg(2) | kCtrl1ErrMsk;
}

// A full receive mailbox as a frame: the identifier (11 bits at ID[28:18], or 29 bits),
// the length from CS, data bytes big-endian within each word (byte 0 is WORD0[31:24]).
hal::CanFrame frame_of_mailbox(uint32_t cs, uint32_t id, uint32_t word0, uint32_t word1, uint32_t ticks);

class FlexCanBus final : public hal::CanBus {
public:
    static constexpr uint32_t kRingEntries = 64;  // 7 ms of a fully loaded 1 Mbit/s bus
    void attach(FlexCanRegisters* regs, hal::Timebase* timebase, hal::Clock* clock) {
        regs_ = regs;
        timebase_ = timebase;
        clock_ = clock;
    }
    // (Re)starts the controller at a bitrate: freeze, soft reset, bit timing, mailboxes,
    // interrupts, leave freeze. Every wait is bounded (1 ms); false if a step never
    // completes (no clock, no transceiver) or the bitrate cannot be made.
    bool start(uint32_t bitrate) override;
    bool pop(hal::CanFrame* frame) override { return ring_.pop(frame); }
    uint32_t dropped() override { return ring_.dropped() + overruns_; }
    uint32_t errors() override { return errors_; }
    // The FlexCAN1 interrupt.
    void on_interrupt();

private:
    bool wait_for(uint32_t mask, bool set);

    FlexCanRegisters* regs_ = nullptr;
    hal::Timebase* timebase_ = nullptr;
    hal::Clock* clock_ = nullptr;
    IsrRing<hal::CanFrame, kRingEntries> ring_;
    uint32_t overruns_ = 0;  // frames the controller itself lost (a mailbox overwritten)
    uint32_t errors_ = 0;
};

}  // namespace board
}  // namespace avc
