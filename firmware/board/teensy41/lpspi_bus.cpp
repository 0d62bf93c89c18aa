#include "lpspi_bus.hpp"

namespace avc {
namespace board {

void LpspiBus::init(uintptr_t base, uint8_t mode, uint32_t prescale_bits) {
    regs_ = reinterpret_cast<LpspiRegisters*>(base);
    tcr_base_ = (mode & 2u ? kTcrCpol : 0u) | (mode & 1u ? kTcrCpha : 0u) | prescale_bits;
    frames_ = 0;
}

void LpspiBus::transfer16(uint8_t chip_select, const uint16_t* out, uint16_t* in, uint32_t frames) {
    // One command for the burst: 16-bit frames, chip select pulsed per frame.
    regs_->TCR = tcr_base_ | tcr_pcs(chip_select) | tcr_framesz(16);
    uint32_t sent = 0;
    uint32_t received = 0;
    while (received < frames) {
        while (sent < frames && sent - received < kInFlight) regs_->TDR = out[sent++];
        while (regs_->RSR & kRsrRxEmpty) {
        }
        const uint16_t word = static_cast<uint16_t>(regs_->RDR);
        if (in != nullptr) in[received] = word;
        ++received;
    }
    frames_ += frames;
}

void DwtClock::init() {
    volatile uint32_t* const demcr = reinterpret_cast<volatile uint32_t*>(0xE000EDFCu);
    volatile uint32_t* const dwt_ctrl = reinterpret_cast<volatile uint32_t*>(0xE0001000u);
    *demcr |= 1u << 24;   // TRCENA
    *dwt_ctrl |= 1u;      // CYCCNTENA
}

}  // namespace board
}  // namespace avc
