#include "gpt_capture.hpp"

namespace avc {
namespace board {

bool gpt_start(GptRegisters* regs) {
    regs->CR = 0;
    regs->IR = 0;
    regs->CR = kGptCrSwr;
    // The reset clears itself within a few clocks (bounded: a dead module is reported).
    for (uint32_t spin = 0; regs->CR & kGptCrSwr; ++spin) {
        if (spin > 100000u) return false;
    }
    regs->PR = 0;  // divide by 1
    regs->CR = gpt_cr_clksrc(kGptClockPeripheral) | kGptCrFrr | kGptCrEnmod;
    regs->SR = kGptSrAll;
    regs->CR |= kGptCrEn;
    return true;
}

bool GptEdgeCapture::start() {
    if (regs_ == nullptr) return false;
    regs_->IR &= ~kGptIrIf1ie;
    ring_.reset();
    regs_->CR = (regs_->CR & ~gpt_cr_im1(3)) | gpt_cr_im1(kGptCaptureRising);
    regs_->SR = kGptSrIf1;
    regs_->IR |= kGptIrIf1ie;
    return true;
}

void GptEdgeCapture::on_interrupt() {
    if (regs_->SR & kGptSrIf1) {
        const uint32_t latched = regs_->ICR1;
        regs_->SR = kGptSrIf1;  // write 1 to clear
        ring_.push(latched);
    }
}

}  // namespace board
}  // namespace avc
