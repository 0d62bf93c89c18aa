#include "flexcan_bus.hpp"

namespace avc {
namespace board {

hal::CanFrame frame_of_mailbox(uint32_t cs, uint32_t id, uint32_t word0, uint32_t word1, uint32_t ticks) {
    hal::CanFrame f{};
    f.extended = (cs & kMbCsIde) ? 1 : 0;
    f.id = f.extended ? (id & 0x1FFFFFFFu) : ((id >> 18) & 0x7FFu);
    uint8_t dlc = static_cast<uint8_t>((cs >> 16) & 0xFu);
    f.dlc = dlc > 8 ? 8 : dlc;
    f.ticks = ticks;
    for (int i = 0; i < 4; ++i) {
        f.data[i] = static_cast<uint8_t>(word0 >> (24 - 8 * i));
        f.data[4 + i] = static_cast<uint8_t>(word1 >> (24 - 8 * i));
    }
    return f;
}

bool FlexCanBus::wait_for(uint32_t mask, bool set) {
    const uint32_t start = clock_->cycles();
    const uint32_t budget = clock_->cycles_per_second() / 1000u;  // 1 ms
    while (((regs_->MCR & mask) != 0) != set) {
        if (clock_->cycles() - start > budget) return false;
    }
    return true;
}

bool FlexCanBus::start(uint32_t bitrate) {
    const uint32_t ctrl1 = flexcan_ctrl1(bitrate);
    if (regs_ == nullptr || ctrl1 == 0) return false;
    regs_->IMASK1 = 0;
    // Enable the module and freeze it; a soft reset brings every register to its default.
    regs_->MCR &= ~kMcrMdis;
    regs_->MCR |= kMcrFrz | kMcrHalt;
    if (!wait_for(kMcrLpmAck, false)) return false;
    regs_->MCR |= kMcrSoftRst;
    if (!wait_for(kMcrSoftRst, false)) return false;
    regs_->MCR |= kMcrFrz | kMcrHalt;
    if (!wait_for(kMcrFrzAck, true)) return false;
    // Legacy mailboxes (no FIFO, no DMA, no FD), individual masks, no self-reception.
    regs_->MCR = (regs_->MCR & ~(kMcrFen | kMcrDma | kMcrFdEn | kMcrMaxmbMask)) | kMcrIrmq | kMcrSrxDis |
                 (kMailboxes - 1u);
    regs_->CTRL1 = ctrl1;
    regs_->RXMGMASK = 0;
    regs_->RXFGMASK = 0;
    for (uint32_t mb = 0; mb < kMailboxes; ++mb) {
        regs_->MB[mb].ID = 0;
        regs_->MB[mb].WORD0 = 0;
        regs_->MB[mb].WORD1 = 0;
        if (mb < kRxMailboxes) {
            regs_->RXIMR[mb] = 0;  // accept every identifier
            regs_->MB[mb].CS = mb_cs_code(kMbCodeRxEmpty) | (mb >= kRxMailboxes / 2 ? kMbCsIde | kMbCsSrr : 0u);
        } else {
            regs_->MB[mb].CS = mb_cs_code(kMbCodeTxInactive);
        }
    }
    regs_->IFLAG1 = 0xFFFFFFFFu;  // write 1 to clear
    regs_->ESR1 = regs_->ESR1;
    ring_.reset();
    regs_->IMASK1 = (1u << kRxMailboxes) - 1u;
    regs_->MCR &= ~(kMcrFrz | kMcrHalt);
    return wait_for(kMcrFrzAck, false) && wait_for(kMcrNotRdy, false);
}

void FlexCanBus::on_interrupt() {
    const uint32_t esr1 = regs_->ESR1;
    if (esr1 & kEsr1Errors) ++errors_;
    if (esr1 & kEsr1ErrInt) regs_->ESR1 = kEsr1ErrInt;  // write 1 to clear
    const uint32_t flags = regs_->IFLAG1 & ((1u << kRxMailboxes) - 1u);
    if (flags == 0) return;
    const uint32_t now = timebase_->now();
    for (uint32_t mb = 0; mb < kRxMailboxes; ++mb) {
        if (!(flags & (1u << mb))) continue;
        FlexCanMailbox& box = regs_->MB[mb];
        const uint32_t cs = box.CS;  // reading CS locks the mailbox
        const uint32_t code = mb_code(cs);
        if (code == kMbCodeRxFull || code == kMbCodeRxOverrun) {
            if (code == kMbCodeRxOverrun) ++overruns_;
            const hal::CanFrame f = frame_of_mailbox(cs, box.ID, box.WORD0, box.WORD1, now);
            box.CS = mb_cs_code(kMbCodeRxEmpty) | (cs & kMbCsIde ? kMbCsIde | kMbCsSrr : 0u);  // re-arm
            if (!(cs & kMbCsRtr)) ring_.push(f);  // a remote request carries no signal
        }
        (void)regs_->TIMER;  // reading the free-running timer unlocks the mailbox
        regs_->IFLAG1 = 1u << mb;
    }
}

}  // namespace board
}  // namespace avc
