// The speed and gear the controller follows, from the board's speed source
// (avc_speed_config_t): tachometer edges, CAN frames, or the host.
//
// Tachometer: each edge is a known shaft angle (1 / pulses per revolution) at a captured
// time. A fading-memory polynomial tracker (alpha-beta-gamma) on angle, speed and
// acceleration is locked to the edges; between edges the speed is extrapolated with the
// acceleration, so a run-up is followed without lag. Edges closer than a fraction of the
// expected interval are glitches (ignored); a gap of k intervals is k - 1 missing pulses
// (counted, the angle still right); an interval no speed change within max_rate_rpm_s
// explains is a jump (ignored).
// CAN: each frame carries the speed (and the gear) as DBC-described signals. An
// alpha-beta tracker on speed and its rate, each value dated by the configured latency,
// extrapolates the ramp between frames, the rate limited to max_rate_rpm_s. Frames of
// other ids are ignored and counted, of our id with another length refused and counted.
// Either: silence longer than timeout_s, or three implausible jumps in a row, loses the
// source (valid false, take_lost() true once); the estimate starts afresh from the next
// events, and is valid again after a few consistent ones.
//
// Runs in the sample interrupt: update() takes what arrived since the last sample (a
// bounded number per call) and costs a few operations when nothing did. No heap.
#pragma once

#include <stdint.h>

#include "avc/config.h"
#include "avc/hal/hal.hpp"
#include "avc/protocol.h"

namespace avc {

struct SpeedInputs {
    hal::Timebase* timebase = nullptr;
    hal::EdgeCapture* edges = nullptr;  // needed for AVC_SPEED_TACH
    hal::CanBus* can = nullptr;         // needed for AVC_SPEED_CAN
};

class SpeedTracker {
public:
    // Starts the source's hardware; false (with the field) when it is not there or does
    // not start. The configuration was validated (validate_speed_config).
    bool init(const avc_speed_config_t& cfg, const avc_gearbox_t& gearbox, const SpeedInputs& inputs,
              const char** field);
    // Host source: the speed and gear as given (always valid).
    void set_host(float rpm, int32_t gear);
    // The gear when no CAN signal gives it (tachometer, CAN without a gear signal).
    void set_gear(int32_t gear);
    // Takes the edges or frames that arrived; checks for silence.
    void update();
    // The speed extrapolated to the timebase's now (0 while not valid).
    float rpm_now() const;
    int32_t gear() const { return gear_; }
    // Whether anything said the gear yet (the host, or a CAN gear signal); until then the
    // controller keeps its configured initial gear.
    bool gear_known() const { return gear_known_; }
    bool valid() const { return valid_; }
    // True once per loss of the source (then false until it is lost again).
    bool take_lost() {
        const bool lost = lost_pending_;
        lost_pending_ = false;
        return lost;
    }
    void status(avc_speed_status_t* out) const;
    uint32_t source() const { return cfg_.source; }
    bool gear_from_can() const { return cfg_.source == AVC_SPEED_CAN && cfg_.can_gear.enabled != 0; }

    // Events taken per update() at most: bounds the interrupt's time (the rest wait).
    static constexpr int kMaxEventsPerUpdate = 16;
    // Good events before a fresh estimate is trusted.
    static constexpr int32_t kTachEdgesToTrust = 4;
    static constexpr int32_t kCanFramesToTrust = 2;
    // Implausible events in a row that mean the source is lost, not one bad value.
    static constexpr uint32_t kJumpsToLose = 3;
    // Pulses missing in one gap that are still believed (a missing-tooth wheel has 2).
    static constexpr int32_t kMaxMissingInGap = 3;

private:
    void on_edge(uint32_t t);
    void on_frame(const hal::CanFrame& f);
    void on_jump(uint32_t t);
    void restart();
    void lose();
    double seconds(uint32_t from, uint32_t to) const {
        return static_cast<double>(static_cast<int32_t>(to - from)) * tick_s_;
    }

    avc_speed_config_t cfg_{};
    avc_gearbox_t gearbox_{};
    SpeedInputs in_{};
    double tick_s_ = 0.0;
    double latency_ticks_ = 0.0;

    bool valid_ = false;
    bool lost_pending_ = false;
    int32_t gear_ = 0;
    bool gear_known_ = false;
    float host_rpm_ = 0.0f;
    // The estimate at t_ (the last good event; for CAN the time its value held): tach x_
    // is the estimated angle past the last edge (rev), v_ speed (rev/s), a_ acceleration
    // (rev/s^2); CAN x_ is the speed (1/min), v_ its rate (1/min/s).
    uint32_t t_ = 0;
    uint32_t last_event_ = 0;  // timebase at the last event taken (silence is measured from it)
    bool have_event_ = false;
    int32_t good_events_ = 0;  // since the estimate last started
    double x_ = 0.0;
    double v_ = 0.0;
    double a_ = 0.0;
    double interval_s_ = 0.0;  // CAN: between the last two good frames
    uint32_t consecutive_jumps_ = 0;

    uint32_t lost_ = 0;
    uint32_t events_ = 0;
    uint32_t glitches_ = 0;
    uint32_t missing_ = 0;
    uint32_t jumps_ = 0;
    uint32_t bad_values_ = 0;
    uint32_t foreign_ = 0;
    uint32_t bad_length_ = 0;
};

}  // namespace avc
