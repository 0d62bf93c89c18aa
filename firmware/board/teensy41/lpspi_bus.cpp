#include "lpspi_bus.hpp"

namespace avc {
namespace board {

void LpspiBus::init(uintptr_t base, const LpspiTiming& timing, hal::Clock& clock) {
    regs_ = reinterpret_cast<LpspiRegisters*>(base);
    clock_ = &clock;
    const uint8_t mode = timing.frame.mode;
    tcr_base_ = (mode & 2u ? kTcrCpol : 0u) | (mode & 1u ? kTcrCpha : 0u) | tcr_prescale(timing.prescale);
    // CCR may only change while the module is disabled.
    regs_->CR = 0;
    regs_->CFGR1 = kCfgr1Master | kCfgr1Sample;
    regs_->CCR = lpspi_ccr(timing);
    regs_->CR = kCrMen | kCrRtf | kCrRrf;
    // hal::transfer_budget_ps in cycles, split so the interrupt only multiplies.
    const uint64_t cycles_per_us = clock.cycles_per_second() / 1000000u;
    budget_per_frame_ = static_cast<uint32_t>(2u * hal::frame_period_ps(timing.frame) * cycles_per_us / 1000000u);
    budget_fixed_ = static_cast<uint32_t>(hal::kTransferSlackPs * cycles_per_us / 1000000u);
    frames_ = 0;
    timeouts_ = 0;
}

bool LpspiBus::wait_until_done(uint32_t start, uint32_t budget) {
    // Called after the last RX word: MBF clears once the module is idle again, i.e. the
    // last frame's SCK-to-PCS delay has passed and PCS has negated.
    while (regs_->SR & kSrMbf) {
        if (clock_->cycles() - start > budget) return false;
    }
    return true;
}

bool LpspiBus::transfer16(uint8_t chip_select, const uint16_t* out, uint16_t* in, uint32_t frames) {
    if (queued_frames_ != 0 && !finish16(nullptr)) return false;  // a queued transfer ends first
    const uint32_t start = clock_->cycles();
    const uint32_t budget = budget_fixed_ + frames * budget_per_frame_;
    // One command for the burst: 16-bit frames, chip select pulsed per frame.
    regs_->TCR = tcr_base_ | tcr_pcs(chip_select) | tcr_framesz(16);
    uint32_t sent = 0;
    uint32_t received = 0;
    bool ok = true;
    while (ok && received < frames) {
        while (sent < frames && sent - received < kInFlight) regs_->TDR = out[sent++];
        ok = receive(in, received++, start, budget);
    }
    return complete(ok, frames, start, budget);
}

bool LpspiBus::receive(uint16_t* in, uint32_t index, uint32_t start, uint32_t budget) {
    while (regs_->RSR & kRsrRxEmpty) {
        if (clock_->cycles() - start > budget) return false;
    }
    const uint16_t word = static_cast<uint16_t>(regs_->RDR);
    if (in != nullptr) in[index] = word;
    return true;
}

bool LpspiBus::complete(bool ok, uint32_t frames, uint32_t start, uint32_t budget) {
    if (ok) ok = wait_until_done(start, budget);
    if (!ok) {
        flush_after_stall();
        return false;
    }
    frames_ += frames;
    return true;
}

void LpspiBus::flush_after_stall() {
    // Stalled, or only slow: start no further frame, let the one on the wire end (a
    // bounded wait), then drop the words it and the earlier ones left, so the next
    // transfer never reads this one's words as its own.
    regs_->CR = kCrMen | kCrRtf;
    const uint32_t drain_start = clock_->cycles();
    while ((regs_->SR & kSrMbf) && clock_->cycles() - drain_start <= budget_fixed_ + budget_per_frame_) {
    }
    regs_->CR = kCrMen | kCrRrf;
    ++timeouts_;
}

bool LpspiBus::start16(uint8_t chip_select, const uint16_t* out, uint32_t frames, bool read) {
    if (queued_frames_ != 0 || frames == 0 || frames > kMaxQueuedFrames) return false;
    queued_start_ = clock_->cycles();
    queued_frames_ = frames;
    queued_read_ = read;
    // The command first: it takes one transmit FIFO entry, so 15 words fit behind it.
    regs_->TCR = tcr_base_ | tcr_pcs(chip_select) | tcr_framesz(16) | (read ? 0u : kTcrRxmsk);
    for (uint32_t i = 0; i < frames; ++i) regs_->TDR = out[i];
    return true;
}

bool LpspiBus::finish16(uint16_t* in) {
    const uint32_t frames = queued_frames_;
    if (frames == 0) return false;
    queued_frames_ = 0;
    // The budget counts from start16: normally the frames ended long ago and nothing waits.
    const uint32_t budget = budget_fixed_ + frames * budget_per_frame_;
    bool ok = true;
    if (queued_read_) {
        for (uint32_t received = 0; ok && received < frames; ++received) ok = receive(in, received, queued_start_, budget);
    } else {
        // Write-only: no received word says the frames ran, and MBF may still read clear
        // just after the queueing, before the module has taken the command. An empty
        // transmit FIFO first (FSR TXCOUNT), then MBF.
        while (ok && (regs_->FSR & kFsrTxCountMask) != 0) {
            if (clock_->cycles() - queued_start_ > budget) ok = false;
        }
    }
    return complete(ok, frames, queued_start_, budget);
}

void DwtClock::init(uint32_t cpu_hz) {
    hz_ = cpu_hz;
    volatile uint32_t* const demcr = reinterpret_cast<volatile uint32_t*>(0xE000EDFCu);
    volatile uint32_t* const dwt_ctrl = reinterpret_cast<volatile uint32_t*>(0xE0001000u);
    *demcr |= 1u << 24;   // TRCENA
    *dwt_ctrl |= 1u;      // CYCCNTENA
}

void DwtClock::delay_ns(uint32_t ns) {
    // Rounded up: at least ns pass. A data synchronisation barrier first, so a GPIO write
    // just before is on the pin before the wait starts counting.
    const uint32_t wait = static_cast<uint32_t>((static_cast<uint64_t>(ns) * hz_ + 999999999ull) / 1000000000ull);
#if defined(__arm__)
    __asm__ volatile("dsb" ::: "memory");
#endif
    const uint32_t start = cycles();
    while (cycles() - start < wait) {
    }
}

}  // namespace board
}  // namespace avc
