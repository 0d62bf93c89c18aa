#include "avc/app/speed_tracker.hpp"

#include <math.h>

#include "avc/app/can_signal.hpp"

namespace avc {

namespace {

// The fading-memory weight of the previous estimate for an update dt after it: a memory
// of about tracking_s, capped at about 20 events so a fast edge train stays responsive (the
// polynomial filter follows a ramp without lag whatever its memory).
double fading(double dt, double tracking_s) {
    const double theta = exp(-dt / tracking_s);
    return theta < 0.95 ? theta : 0.95;
}

bool same_frame(const avc_can_signal_t& s, const hal::CanFrame& f) {
    return s.enabled != 0 && s.frame_id == f.id && (s.extended != 0) == (f.extended != 0);
}

}  // namespace

bool SpeedTracker::init(const avc_speed_config_t& cfg, const avc_gearbox_t& gearbox, const SpeedInputs& inputs,
                        const char** field) {
    cfg_ = cfg;
    gearbox_ = gearbox;
    in_ = inputs;
    valid_ = cfg.source == AVC_SPEED_HOST;
    lost_pending_ = false;
    have_event_ = false;
    good_events_ = 0;
    consecutive_jumps_ = 0;
    lost_ = events_ = glitches_ = missing_ = jumps_ = bad_values_ = foreign_ = bad_length_ = 0;
    if (gear_ < 0 || gear_ > gearbox_.n_gears) gear_ = 0;
    if (gear_from_can()) gear_known_ = false;  // until the first gear frame
    if (cfg.source == AVC_SPEED_HOST) return true;
    if (in_.timebase == nullptr || in_.timebase->hz() == 0) {
        *field = "source";
        return false;
    }
    tick_s_ = 1.0 / static_cast<double>(in_.timebase->hz());
    latency_ticks_ = static_cast<double>(cfg.can_latency_s) / tick_s_;
    if (cfg.source == AVC_SPEED_TACH) {
        if (in_.edges == nullptr || !in_.edges->start()) {
            *field = "source";
            return false;
        }
        return true;
    }
    if (in_.can == nullptr || !in_.can->start(cfg.can_bitrate)) {
        *field = "can_bitrate";
        return false;
    }
    return true;
}

void SpeedTracker::set_host(float rpm, int32_t gear) {
    host_rpm_ = rpm;
    set_gear(gear);
}

void SpeedTracker::set_gear(int32_t gear) {
    if (gear_from_can()) return;
    gear_ = gear >= 0 && gear <= gearbox_.n_gears ? gear : 0;
    gear_known_ = true;
}

void SpeedTracker::restart() {
    have_event_ = false;
    good_events_ = 0;
    consecutive_jumps_ = 0;
    valid_ = false;
}

void SpeedTracker::lose() {
    if (valid_) {
        lost_pending_ = true;
        ++lost_;
    }
    restart();
}

void SpeedTracker::update() {
    if (cfg_.source == AVC_SPEED_HOST) return;
    int taken = 0;
    if (cfg_.source == AVC_SPEED_TACH) {
        uint32_t t = 0;
        while (taken < kMaxEventsPerUpdate && in_.edges->pop(&t)) {
            ++taken;
            on_edge(t);
        }
    } else {
        hal::CanFrame f;
        while (taken < kMaxEventsPerUpdate && in_.can->pop(&f)) {
            ++taken;
            on_frame(f);
        }
    }
    // After the queue: an event stamped just before now is never mistaken for silence.
    if (have_event_ && seconds(last_event_, in_.timebase->now()) > static_cast<double>(cfg_.timeout_s)) lose();
}

// Three implausible events in a row: the source itself changed (a wrong signal, a
// sensor that slipped), so the estimate is dropped and the source lost.
void SpeedTracker::on_jump(uint32_t t) {
    ++jumps_;
    if (++consecutive_jumps_ >= kJumpsToLose) {
        lose();
        // Start again from this event: the next ones show whether it is the truth.
        have_event_ = true;
        t_ = last_event_ = t;
        x_ = v_ = a_ = 0.0;
    }
}

void SpeedTracker::on_edge(uint32_t t) {
    ++events_;
    const double spacing = 1.0 / static_cast<double>(cfg_.tach_pulses_per_rev);  // rev
    if (!have_event_) {
        have_event_ = true;
        t_ = last_event_ = t;
        good_events_ = 0;
        x_ = v_ = a_ = 0.0;
        return;
    }
    const double dt = seconds(t_, t);
    if (dt <= 0.0) {
        ++glitches_;  // stamped before the last edge: a bounce
        return;
    }
    if (good_events_ == 0) {
        // The first interval gives the speed; nothing to judge it by yet.
        v_ = spacing / dt;
        a_ = 0.0;
        x_ = 0.0;
        t_ = last_event_ = t;
        good_events_ = 1;
        return;
    }
    // Intervals the estimate expects to have passed: whole ones for a good edge.
    const double predicted = x_ + v_ * dt + 0.5 * a_ * dt * dt;  // rev past the last edge
    const double intervals = predicted / spacing;
    if (intervals < static_cast<double>(cfg_.tach_glitch_fraction)) {
        ++glitches_;
        return;
    }
    int32_t k = static_cast<int32_t>(lround(intervals));
    if (k < 1) k = 1;
    // What a speed change within max_rate_rpm_s can explain, relative to one interval,
    // beside a quarter interval for jitter and the estimate's own error.
    const double max_accel = static_cast<double>(cfg_.max_rate_rpm_s) / 60.0;  // rev/s^2
    const double tolerance = 0.25 + 0.5 * max_accel * dt * dt / spacing;
    if (k > kMaxMissingInGap + 1 || fabs(intervals - static_cast<double>(k)) > tolerance * static_cast<double>(k)) {
        on_jump(t);
        return;
    }
    consecutive_jumps_ = 0;
    missing_ += static_cast<uint32_t>(k - 1);
    const double z = static_cast<double>(k) * spacing;
    const double r = z - predicted;
    const double theta = good_events_ < kTachEdgesToTrust ? 0.0 : fading(dt, static_cast<double>(cfg_.tracking_s));
    const double alpha = 1.0 - theta * theta * theta;
    const double beta = 1.5 * (1.0 - theta) * (1.0 - theta) * (1.0 + theta);
    const double gamma = 0.5 * (1.0 - theta) * (1.0 - theta) * (1.0 - theta);
    // Start-up (theta 0): alpha 1, beta 1.5, gamma 0.5 fits a parabola through the last
    // three edges; later updates weigh the history by theta.
    x_ = predicted + alpha * r - z;
    v_ = v_ + a_ * dt + beta * r / dt;
    a_ = a_ + 2.0 * gamma * r / (dt * dt);
    if (a_ > max_accel) a_ = max_accel;
    if (a_ < -max_accel) a_ = -max_accel;
    t_ = last_event_ = t;
    if (!(v_ > 0.0) || v_ * 60.0 > static_cast<double>(AVC_MAX_RPM)) {
        on_jump(t);
        restart();
        return;
    }
    if (++good_events_ >= kTachEdgesToTrust) valid_ = true;
}

void SpeedTracker::on_frame(const hal::CanFrame& f) {
    const bool speed_frame = same_frame(cfg_.can_speed, f);
    const bool gear_frame = gear_from_can() && same_frame(cfg_.can_gear, f);
    if (!speed_frame && !gear_frame) {
        ++foreign_;
        return;
    }
    if ((speed_frame && f.dlc != cfg_.can_speed.dlc) || (gear_frame && f.dlc != cfg_.can_gear.dlc)) {
        ++bad_length_;
        return;
    }
    ++events_;
    if (gear_frame) {
        float g = 0.0f;
        if (can_signal_value(cfg_.can_gear, f.data, f.dlc, &g)) {
            const long gear = lroundf(g);
            if (gear >= 0 && gear <= gearbox_.n_gears && fabsf(g - static_cast<float>(gear)) < 0.25f) {
                gear_ = static_cast<int32_t>(gear);
                gear_known_ = true;
            } else {
                ++bad_values_;
            }
        }
    }
    if (!speed_frame) return;
    float rpm = 0.0f;
    if (!can_signal_value(cfg_.can_speed, f.data, f.dlc, &rpm) || !(rpm >= 0.0f && rpm <= AVC_MAX_RPM)) {
        ++bad_values_;
        return;
    }
    // The value held latency_s before the frame arrived.
    const uint32_t held = f.ticks - static_cast<uint32_t>(latency_ticks_ + 0.5);
    if (!have_event_) {
        have_event_ = true;
        t_ = held;
        last_event_ = f.ticks;
        x_ = rpm;
        v_ = 0.0;
        good_events_ = 1;
        return;
    }
    const double dt = seconds(t_, held);
    if (dt <= 0.0) {
        ++glitches_;  // a repeat, or stamped out of order
        return;
    }
    const double predicted = x_ + v_ * dt;
    const double r = static_cast<double>(rpm) - predicted;
    // A change max_rate_rpm_s explains, beside two steps of the signal's resolution.
    const double max_rate = static_cast<double>(cfg_.max_rate_rpm_s);
    const double tolerance = max_rate * dt + 2.0 * fabs(static_cast<double>(cfg_.can_speed.scale)) + 1.0;
    if (good_events_ >= kCanFramesToTrust && fabs(r) > tolerance) {
        on_jump(f.ticks);
        if (!have_event_ || good_events_ == 0) {
            // Lost: the next frame starts the estimate afresh from this value.
            t_ = held;
            x_ = rpm;
            v_ = 0.0;
            good_events_ = 1;
        }
        return;
    }
    consecutive_jumps_ = 0;
    const double theta = fading(dt, static_cast<double>(cfg_.tracking_s));
    const double alpha = 1.0 - theta * theta;
    const double beta = (1.0 - theta) * (1.0 - theta);
    x_ = predicted + alpha * r;
    v_ = good_events_ == 1 ? r / dt + v_ : v_ + beta * r / dt;
    interval_s_ = dt;
    if (v_ > max_rate) v_ = max_rate;
    if (v_ < -max_rate) v_ = -max_rate;
    t_ = held;
    last_event_ = f.ticks;
    if (++good_events_ >= kCanFramesToTrust) valid_ = true;
}

float SpeedTracker::rpm_now() const {
    if (cfg_.source == AVC_SPEED_HOST) return host_rpm_;
    if (!valid_) return 0.0f;
    double dt = seconds(t_, in_.timebase->now());
    if (dt < 0.0) dt = 0.0;
    double rpm = 0.0;
    if (cfg_.source == AVC_SPEED_TACH) {
        rpm = 60.0 * (v_ + a_ * dt);
        // No edge for longer than the widest gap believed (missing pulses included): the
        // shaft has not turned that far in dt, so on average it ran slower; a stopping
        // shaft is followed down instead of extrapolated on.
        const double spacing = 1.0 / static_cast<double>(cfg_.tach_pulses_per_rev);
        const double rest = static_cast<double>(kMaxMissingInGap + 1) * spacing - x_;
        if (dt > 0.0 && rest > 0.0) {
            const double bound = 60.0 * (rest / dt + 0.5 * (a_ > 0.0 ? a_ : 0.0) * dt);
            if (bound < rpm) rpm = bound;
        }
    } else {
        // Extrapolate the ramp over what frames normally take, not over a silence.
        const double horizon = 2.0 * interval_s_ + static_cast<double>(cfg_.can_latency_s);
        rpm = x_ + v_ * (dt < horizon ? dt : horizon);
    }
    if (rpm < 0.0) rpm = 0.0;
    if (rpm > static_cast<double>(AVC_MAX_RPM)) rpm = static_cast<double>(AVC_MAX_RPM);
    return static_cast<float>(rpm);
}

void SpeedTracker::status(avc_speed_status_t* out) const {
    avc_speed_status_t& s = *out;
    s = avc_speed_status_t{};
    s.source = cfg_.source;
    s.valid = valid_ ? 1u : 0u;
    s.rpm = rpm_now();
    s.rate_rpm_s = !valid_ ? 0.0f : cfg_.source == AVC_SPEED_TACH ? static_cast<float>(60.0 * a_)
                                  : cfg_.source == AVC_SPEED_CAN  ? static_cast<float>(v_)
                                                                   : 0.0f;
    s.gear = static_cast<uint32_t>(gear_);
    s.lost = lost_;
    s.events = events_;
    s.glitches = glitches_;
    s.missing = missing_;
    s.jumps = jumps_;
    s.bad_values = bad_values_;
    s.foreign_frames = foreign_;
    s.bad_length_frames = bad_length_;
    if (cfg_.source == AVC_SPEED_TACH && in_.edges != nullptr) s.dropped = in_.edges->dropped();
    if (cfg_.source == AVC_SPEED_CAN && in_.can != nullptr) {
        s.dropped = in_.can->dropped();
        s.bus_errors = in_.can->errors();
    }
}

}  // namespace avc
