// The live stream: selected ADC and DAC channels of every n-th sample, packed into
// STREAM_DATA frames (shared/avc/protocol.h) as they come out of the sample ring, each
// with the operating point, controller state and tracked frequencies at its last sample.
// A frame
// that finds no room in the link's ring is dropped and counted; the host sees the gap in
// the ticks. Main loop only.
#pragma once

#include <stdint.h>

#include "avc/app/device_error.hpp"
#include "avc/app/link_server.hpp"
#include "avc/app/sample_ring.hpp"
#include "avc/controller.hpp"
#include "avc/protocol.h"

namespace avc {

class StreamSender {
public:
    static constexpr uint32_t kMaxAgeTicks = 200;  // send a partly filled frame after 200 samples
    static constexpr uint16_t kMaxDecimation = 1000;

    // controller: its configuration names the harmonics (read in the main loop, which is
    // where it changes).
    void init(LinkServer& link, const SampleQueue& queue, const Controller& controller);
    // A STREAM request: false (and why) for a mask or decimation out of range.
    bool configure(const avc_msg_stream_t& m, DeviceError* error);
    void on_record(const SampleRecord& r, uint64_t sample);
    // Samples that never reached the main loop (the sample ring overflowed).
    void on_lost(uint32_t samples);
    void flush();
    uint32_t dropped() const { return dropped_; }

private:
    LinkServer* link_ = nullptr;
    const SampleQueue* queue_ = nullptr;
    const Controller* controller_ = nullptr;
    float last_rpm_ = 0.0f;
    uint8_t last_gear_ = 0;
    uint8_t last_state_ = 0;
    uint32_t mask_ = 0;
    uint16_t decimation_ = 1;
    uint16_t capacity_ = 0;  // samples per frame
    uint8_t channels_ = 0;
    uint16_t fill_ = 0;
    uint32_t first_tick_ = 0;
    uint32_t dropped_ = 0;
    uint16_t values_[(AVC_LINK_MAX_PAYLOAD - sizeof(avc_msg_stream_data_t)) / 2];
};

}  // namespace avc
