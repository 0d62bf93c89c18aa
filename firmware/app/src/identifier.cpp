#include "avc/app/identifier.hpp"

#include <math.h>

#include "avc/oscillator.hpp"

namespace avc {

uint8_t Identifier::start(const avc_msg_ident_t& r, int n_sensors, float fs_hz, PathTable& table,
                          DeviceError* error) {
    auto bad = [error](const DeviceError& e) {
        *error = e;
        error->section = "ident";
        return static_cast<uint8_t>(AVC_LINK_ERR_RANGE);
    };
    if (state() == AVC_IDENT_RUNNING) {
        *error = field_error("state", "an identification is running");
        return AVC_LINK_ERR_STATE;
    }
    if (r.n_actuators < 1 || r.n_actuators > AVC_MAX_ACTUATORS) {
        return bad(range_error("n_actuators", 1.0f, static_cast<float>(AVC_MAX_ACTUATORS)));
    }
    const int n_actuators = r.n_actuators;
    if (r.actuator >= n_actuators) return bad(range_error("actuator", 0.0f, static_cast<float>(n_actuators - 1)));
    if (r.n_points < 2 || r.n_points > AVC_MAX_TABLE_POINTS) {
        return bad(range_error("n_points", 2.0f, static_cast<float>(AVC_MAX_TABLE_POINTS)));
    }
    if (r.log_spacing > 1) return bad(range_error("log_spacing", 0.0f, 1.0f, "0 linear, 1 logarithmic"));
    if (r.apply > 1) return bad(range_error("apply", 0.0f, 1.0f, "0 keep the table staged, 1 hand it over"));
    // From 1 Hz: a whole period must fit a measurement of bounded length.
    const float f_max = 0.45f * fs_hz;
    if (!(r.f_start_hz >= 1.0f && r.f_start_hz < f_max)) return bad(range_error("f_start_hz", 1.0f, f_max, "Hz"));
    if (!(r.f_stop_hz > r.f_start_hz && r.f_stop_hz < f_max)) {
        return bad(range_error("f_stop_hz", r.f_start_hz, f_max, "Hz, above f_start_hz and below 0.45 fs"));
    }
    if (!(r.settle_s >= 0.0f && r.settle_s <= 60.0f)) return bad(range_error("settle_s", 0.0f, 60.0f, "s"));
    if (!(r.measure_s > 0.0f && r.measure_s <= 60.0f)) return bad(range_error("measure_s", 0.0f, 60.0f, "s"));
    if (!(r.amp_gain >= AVC_MIN_AMP_GAIN && r.amp_gain <= AVC_MAX_AMP_GAIN))
        return bad(range_error("amp_gain", AVC_MIN_AMP_GAIN, AVC_MAX_AMP_GAIN, "V/V"));
    if (!(r.dac_vref >= AVC_MIN_DAC_VREF && r.dac_vref <= AVC_MAX_DAC_VREF))
        return bad(range_error("dac_vref", AVC_MIN_DAC_VREF, AVC_MAX_DAC_VREF, "V"));
    const float full_scale = r.amp_gain * r.dac_vref;
    if (!(r.v_dc >= 0.0f && r.v_dc <= full_scale)) return bad(range_error("v_dc", 0.0f, full_scale, "V"));
    const float headroom = r.v_dc < full_scale - r.v_dc ? r.v_dc : full_scale - r.v_dc;
    if (!(r.amplitude_v > 0.0f && r.amplitude_v <= headroom)) {
        return bad(range_error("amplitude_v", 0.0f, headroom, "V: the drive must stay inside the amplifier's range"));
    }
    req_ = r;
    ns_ = n_sensors;
    fs_ = fs_hz;
    table_ = &table;
    // A new grid starts a new table; the same grid keeps the other actuators' columns.
    const bool same_grid = table.n_points == r.n_points && table.rows == n_sensors && table.cols == n_actuators;
    bool grid_equal = same_grid;
    for (uint16_t k = 0; k < r.n_points; ++k) {
        const float x = static_cast<float>(k) / static_cast<float>(r.n_points - 1);
        const float f = r.log_spacing ? r.f_start_hz * powf(r.f_stop_hz / r.f_start_hz, x)
                                      : r.f_start_hz + x * (r.f_stop_hz - r.f_start_hz);
        if (same_grid && table.freqs_hz[k] != f) grid_equal = false;
        table.freqs_hz[k] = f;
    }
    if (!grid_equal) {
        const int cells = r.n_points * n_sensors * n_actuators;
        for (int i = 0; i < cells; ++i) table.re[i] = table.im[i] = 0.0f;
    }
    table.n_points = r.n_points;
    table.rows = static_cast<uint8_t>(n_sensors);
    table.cols = static_cast<uint8_t>(n_actuators);
    idle_code_ = code_for(0.0f);
    phase_ = 0;
    point_.store(0, std::memory_order_relaxed);
    abort_.store(false, std::memory_order_relaxed);
    begin_point();
    state_.store(AVC_IDENT_RUNNING, std::memory_order_release);
    return AVC_LINK_OK;
}

void Identifier::begin_point() {
    const float f = table_->freqs_hz[point_.load(std::memory_order_relaxed)];
    // 2^64 f / fs; phase stays continuous across steps.
    increment_ = static_cast<uint64_t>(static_cast<double>(f) / static_cast<double>(fs_) * 18446744073709551616.0);
    settle_samples_ = static_cast<uint32_t>(req_.settle_s * fs_ + 0.5f);
    float periods = floorf(req_.measure_s * f + 0.5f);
    if (periods < 1.0f) periods = 1.0f;
    measure_samples_ = static_cast<uint32_t>(periods * fs_ / f + 0.5f);
    if (measure_samples_ < 2) measure_samples_ = 2;
    counter_ = 0;
    for (int s = 0; s < ns_; ++s) acc_re_[s] = acc_im_[s] = 0.0f;
    in_re_ = in_im_ = 0.0f;
}

uint16_t Identifier::code_for(float u) const {
    float c = (req_.v_dc + u) / req_.amp_gain / req_.dac_vref * 4096.0f + 0.5f;
    if (c < 0.0f) c = 0.0f;
    if (c > 4095.0f) c = 4095.0f;
    return static_cast<uint16_t>(c);
}

bool Identifier::step(const float* e, uint16_t* codes) {
    if (state_.load(std::memory_order_acquire) != AVC_IDENT_RUNNING) return false;
    if (abort_.load(std::memory_order_acquire)) {
        codes[0] = codes[1] = idle_code_;
        state_.store(AVC_IDENT_ABORTED, std::memory_order_release);
        return true;
    }
    float c, s;
    cos_sin(phase_, c, s);
    const float u = req_.amplitude_v * c;
    if (counter_ >= settle_samples_) {
        for (int k = 0; k < ns_; ++k) {
            acc_re_[k] += e[k] * c;
            acc_im_[k] -= e[k] * s;
        }
        in_re_ += u * c;
        in_im_ -= u * s;
    }
    codes[0] = codes[1] = idle_code_;
    codes[req_.actuator] = code_for(u);
    phase_ += increment_;
    if (++counter_ >= settle_samples_ + measure_samples_) {
        // H = Y / X for every sensor: one complex division per sensor, once per point.
        const float norm = in_re_ * in_re_ + in_im_ * in_im_;
        const uint16_t k = point_.load(std::memory_order_relaxed);
        for (int j = 0; j < ns_; ++j) {
            const int at = (k * table_->rows + j) * table_->cols + req_.actuator;
            table_->re[at] = (acc_re_[j] * in_re_ + acc_im_[j] * in_im_) / norm;
            table_->im[at] = (acc_im_[j] * in_re_ - acc_re_[j] * in_im_) / norm;
        }
        point_.store(static_cast<uint16_t>(k + 1), std::memory_order_release);
        if (k + 1 >= req_.n_points) {
            codes[req_.actuator] = idle_code_;  // back to v_dc as the last point ends
            state_.store(AVC_IDENT_DONE, std::memory_order_release);
        } else {
            begin_point();
        }
    }
    return true;
}

avc_msg_ident_status_t Identifier::status() const {
    avc_msg_ident_status_t st{};
    st.state = state();
    st.actuator = req_.actuator;
    st.point = point_.load(std::memory_order_acquire);
    st.n_points = req_.n_points;
    return st;
}

}  // namespace avc
