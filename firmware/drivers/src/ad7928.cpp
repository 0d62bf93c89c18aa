#include "avc/drivers/ad7928.hpp"

namespace avc {

bool Ad7928::init(hal::SpiBus& bus, uint8_t chip_select, uint8_t channels, Ad7928Addressing mode) {
    bus_ = &bus;
    chip_select_ = chip_select;
    channels_ = channels < 1 ? 1 : (channels > kMaxChannels ? kMaxChannels : channels);
    mode_ = mode;
    id_errors_ = 0;
    bus_timeouts_ = 0;
    in_flight_ = false;  // a burst still queued is ended by the bus's next transfer16
    const uint16_t dummy[2] = {0xFFFFu, 0xFFFFu};
    bool ok = bus_->transfer16(chip_select_, dummy, nullptr, 2);
    // Explicit: address channel 0 first. Sequencer: ADD = last channel of 0..n-1.
    const bool sequencer = mode_ == Ad7928Addressing::kSequencer;
    const uint16_t control = control_word(sequencer ? static_cast<uint8_t>(channels_ - 1) : 0, sequencer);
    ok = bus_->transfer16(chip_select_, &control, nullptr, 1) && ok;
    for (int j = 0; j < channels_; ++j) {
        out_[j] = sequencer ? 0u : control_word(static_cast<uint8_t>((j + 1) % channels_), false);
    }
    frames_ = 3;
    return ok;
}

uint32_t Ad7928::fail(uint16_t* codes) {
    ++bus_timeouts_;
    for (int j = 0; j < channels_; ++j) codes[j] = 0;
    return kBusFailed | ((1u << channels_) - 1u);
}

uint32_t Ad7928::decode(uint16_t* codes) {
    frames_ += channels_;
    uint32_t bad = 0;
    const int channels = channels_;
    for (int j = 0; j < channels; ++j) {
        const uint32_t frame = in_[j];
        codes[j] = static_cast<uint16_t>(frame & 0x0FFFu);
        // Result frame: a leading zero, ADD2..ADD0 of the channel, 12 data bits; one compare.
        if ((frame & 0xF000u) != (static_cast<uint32_t>(j) << 12)) bad |= 1u << j;
    }
    if (bad != 0) id_errors_ += static_cast<uint32_t>(__builtin_popcount(bad));
    return bad;
}

uint32_t Ad7928::read(uint16_t* codes) {
    if (in_flight_) {
        in_flight_ = false;  // a queued burst ends unread: this read replaces it
        if (!bus_->finish16(nullptr)) return fail(codes);
    }
    if (!bus_->transfer16(chip_select_, out_, in_, channels_)) return fail(codes);
    return decode(codes);
}

bool Ad7928::start() {
    in_flight_ = bus_->start16(chip_select_, out_, channels_, true);
    return in_flight_;
}

uint32_t Ad7928::collect(uint16_t* codes) {
    const bool queued = in_flight_;
    in_flight_ = false;
    if (!queued || !bus_->finish16(in_)) return fail(codes);
    return decode(codes);
}

}  // namespace avc
