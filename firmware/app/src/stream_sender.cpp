#include "avc/app/stream_sender.hpp"

#include <string.h>

namespace avc {

namespace {

uint32_t popcount(uint32_t x) {
    uint32_t n = 0;
    for (; x != 0; x &= x - 1u) ++n;
    return n;
}

}  // namespace

static_assert(sizeof(avc_msg_stream_data_t) == 60, "stream header layout");

void StreamSender::init(LinkServer& link, const SampleQueue& queue, const Controller& controller) {
    link_ = &link;
    queue_ = &queue;
    controller_ = &controller;
    mask_ = 0;
    channels_ = 0;
    fill_ = 0;
    dropped_ = 0;
}

bool StreamSender::configure(const avc_msg_stream_t& m, DeviceError* error) {
    const uint32_t valid = AVC_STREAM_ADC_MASK | (3u << AVC_STREAM_DAC_SHIFT);
    if ((m.channel_mask & ~valid) != 0) {
        *error = field_error("channel_mask", "bits 0-7 ADC channels, 8-9 DAC channels");
        return false;
    }
    if (m.decimation < 1 || m.decimation > kMaxDecimation) {
        *error = range_error("decimation", 1.0f, kMaxDecimation);
        return false;
    }
    flush();
    mask_ = m.channel_mask;
    decimation_ = m.decimation;
    channels_ = static_cast<uint8_t>(popcount(m.channel_mask));
    const uint32_t fit = channels_ > 0 ? (sizeof(values_) / 2u) / channels_ : 0u;
    capacity_ = static_cast<uint16_t>(m.max_samples > 0 && m.max_samples < fit ? m.max_samples : fit);
    fill_ = 0;
    return true;
}

void StreamSender::on_record(const SampleRecord& r, uint64_t sample) {
    if (channels_ > 0 && (sample % decimation_) == 0) {
        if (fill_ == 0) first_tick_ = r.tick;
        uint16_t* v = values_ + fill_ * channels_;
        for (int c = 0; c < 8; ++c) {
            if (mask_ & (1u << c)) *v++ = r.adc[c];
        }
        for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) {
            if (mask_ & (1u << (AVC_STREAM_DAC_SHIFT + a))) *v++ = r.dac[a];
        }
        last_rpm_ = r.rpm;
        last_gear_ = r.gear;
        last_state_ = r.controller_state;
        if (++fill_ >= capacity_) flush();
    }
    if (fill_ > 0 && r.tick - first_tick_ >= kMaxAgeTicks * decimation_) flush();
}

void StreamSender::on_lost(uint32_t samples) {
    dropped_ += samples;
    flush();
}

void StreamSender::flush() {
    if (fill_ == 0) return;
    uint8_t out[AVC_LINK_MAX_PAYLOAD];
    avc_msg_stream_data_t h{};
    h.first_tick = first_tick_;
    h.n_samples = fill_;
    h.decimation = decimation_;
    h.channel_mask = mask_;
    h.ring_dropped = queue_->dropped();
    h.stream_dropped = dropped_;
    h.rpm = last_rpm_;
    h.gear = last_gear_;
    h.controller_state = last_state_;
    // The frequencies of the frame's own operating point (the controller may have moved
    // on since its last sample was taken); the configuration changes only in this loop.
    const int32_t nh = controller_->configured() ? controller_->config().n_harmonics : 0;
    for (int32_t n = 0; n < nh; ++n) {
        h.frequencies_hz[n] = harmonic_frequency_hz(controller_->config(), n, last_rpm_, last_gear_);
    }
    h.n_harmonics = static_cast<uint8_t>(nh);
    const uint32_t values = static_cast<uint32_t>(fill_) * channels_ * 2u;
    memcpy(out, &h, sizeof(h));
    memcpy(out + sizeof(h), values_, values);
    if (!link_->stream(out, sizeof(h) + values)) dropped_ += fill_;
    fill_ = 0;
}

}  // namespace avc
