#include "avc/app/board_settings.hpp"

#include <math.h>
#include <stddef.h>

#include "avc/app/can_signal.hpp"
#include "avc/controller.hpp"
#include "board_timing.hpp"

namespace avc {

namespace {

bool in_range(float x, float lo, float hi) { return isfinite(x) && x >= lo && x <= hi; }

avc_can_signal_t can_signal(uint32_t id, uint8_t start_bit, uint8_t length, float scale, uint8_t enabled) {
    avc_can_signal_t s{};
    s.frame_id = id;
    s.dlc = 8;
    s.start_bit = start_bit;
    s.length = length;
    s.byte_order = AVC_CAN_INTEL;
    s.scale = scale;
    s.enabled = enabled;
    return s;
}

bool check_signal(const avc_can_signal_t& s, const char* name, DeviceError* error) {
    if (s.enabled > 1) {
        *error = range_error("enabled", 0.0f, 1.0f);
        error->section = name;
        return false;
    }
    if (s.enabled == 0) return true;
    const char* field = nullptr;
    if (can_signal_valid(s, &field)) return true;
    *error = field_error(field, "a signal inside its frame: id 11 bits (29 extended), dlc 1..8, 1..32 bits, finite scale");
    error->section = name;
    return false;
}

}  // namespace

avc_board_config_t default_board_config() {
    avc_board_config_t b{};
    b.fs_hz = 20000.0f;
    b.adc_channels = 8;
    b.n_sensors = 8;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) b.sensor_channel[s] = static_cast<uint8_t>(s);
    b.adc_vref_v = 2.5f;
    b.bias_v = 1.65f;
    b.bias_time_s = 2.0f;
    b.log_block_samples = 20;
    b.log_sync_blocks = 100;
    b.gearbox = avc_gearbox_t{};
    avc_speed_config_t& sp = b.speed;
    sp.source = AVC_SPEED_HOST;
    sp.timeout_s = 0.25f;
    sp.max_rate_rpm_s = 5000.0f;
    sp.tracking_s = 0.02f;
    sp.tach_pulses_per_rev = 1.0f;
    sp.tach_glitch_fraction = 0.5f;
    sp.can_bitrate = 500000;
    sp.can_latency_s = 0.002f;
    // Placeholders a bench's DBC replaces: speed 16 bits at 0.25 1/min, gear 4 bits.
    sp.can_speed = can_signal(0x100, 0, 16, 0.25f, 1);
    sp.can_gear = can_signal(0x100, 16, 4, 1.0f, 0);
    return b;
}

bool validate_speed_config(const avc_speed_config_t& s, DeviceError* error) {
    auto bad = [error](DeviceError e) {
        if (e.section == nullptr) e.section = "board.speed";
        *error = e;
        return false;
    };
    if (s.source > AVC_SPEED_CAN) return bad(range_error("source", 0.0f, 2.0f, "0 host, 1 tachometer, 2 CAN"));
    if (!in_range(s.timeout_s, 0.01f, 10.0f)) return bad(range_error("timeout_s", 0.01f, 10.0f, "s"));
    if (!in_range(s.max_rate_rpm_s, 1.0f, 100000.0f)) {
        return bad(range_error("max_rate_rpm_s", 1.0f, 100000.0f, "1/min per s"));
    }
    if (!in_range(s.tracking_s, 0.001f, 1.0f)) return bad(range_error("tracking_s", 0.001f, 1.0f, "s"));
    if (!in_range(s.tach_pulses_per_rev, 1.0f, 1000.0f)) {
        return bad(range_error("tach_pulses_per_rev", 1.0f, 1000.0f, "pulses per input-shaft revolution"));
    }
    if (!in_range(s.tach_glitch_fraction, 0.05f, 0.9f)) {
        return bad(range_error("tach_glitch_fraction", 0.05f, 0.9f, "of the expected edge interval"));
    }
    if (s.can_bitrate != 125000u && s.can_bitrate != 250000u && s.can_bitrate != 500000u && s.can_bitrate != 1000000u) {
        return bad(field_error("can_bitrate", "125000, 250000, 500000 or 1000000 bit/s"));
    }
    if (!in_range(s.can_latency_s, 0.0f, 0.5f)) return bad(range_error("can_latency_s", 0.0f, 0.5f, "s"));
    if (!check_signal(s.can_speed, "board.speed.can_speed", error) || !check_signal(s.can_gear, "board.speed.can_gear", error)) {
        return false;
    }
    if (s.source == AVC_SPEED_CAN && s.can_speed.enabled == 0) {
        return bad(field_error("can_speed", "the CAN source needs its speed signal"));
    }
    if (s.can_speed.enabled && s.can_gear.enabled && s.can_speed.frame_id == s.can_gear.frame_id &&
        s.can_speed.extended == s.can_gear.extended && s.can_speed.dlc != s.can_gear.dlc) {
        return bad(field_error("can_gear", "in the speed signal's frame, but with another dlc"));
    }
    return true;
}

namespace {

// A NUL-terminated label inside its field: names go into file headers and channel lists,
// so only characters every tool accepts (units may also hold ^ / * and a space).
bool is_label(const char* text, size_t size, bool unit = false) {
    for (size_t i = 0; i < size; ++i) {
        const char c = text[i];
        if (c == '\0') return true;
        const bool plain = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
                           c == '-' || c == '.' || c == '+';
        if (!plain && !(unit && (c == '^' || c == '/' || c == '*' || c == ' '))) return false;
    }
    return false;  // no terminator
}

}  // namespace

bool validate_board_config(const avc_board_config_t& b, DeviceError* error) {
    auto bad = [error](const DeviceError& e) {
        *error = e;
        error->section = "board";
        return false;
    };
    // The AD7928 converts at most 1 MSPS over all channels: 125 kHz for 8.
    if (!in_range(b.fs_hz, 1000.0f, 200000.0f)) return bad(range_error("fs_hz", 1000.0f, 200000.0f, "Hz"));
    if (b.adc_channels < 1 || b.adc_channels > 8) return bad(range_error("adc_channels", 1.0f, 8.0f));
    if (b.fs_hz * static_cast<float>(b.adc_channels) > 1.0e6f) {
        return bad(range_error("fs_hz", 1000.0f, static_cast<float>(board::highest_pit_rate_hz(1.0e6 / b.adc_channels)),
                               "Hz: the AD7928 converts at most 1 MSPS over all channels"));
    }
    if (b.bus_pipeline > 1) return bad(range_error("bus_pipeline", 0.0f, 1.0f, "0: polled (false), 1: pipelined (true)"));
    // Pipelined: one sample's ADC burst must be off the wire before the next interrupt.
    // Polled: the frames, the DAC words and the sample path's own time must fit in one
    // period (the controller's time comes on top; late_samples shows it). The ranges state
    // the fastest rate the sample timer makes exactly below each limit.
    const double highest = b.bus_pipeline ? board::highest_pipelined_rate_hz(b.adc_channels)
                                          : board::highest_sample_rate_hz(b.adc_channels);
    const float highest_exact = static_cast<float>(board::highest_pit_rate_hz(highest));
    if (static_cast<double>(b.fs_hz) > highest) {
        return bad(range_error("fs_hz", 1000.0f, highest_exact,
                               b.bus_pipeline ? "pipelined: one sample's ADC frames and the interrupt's start fill a period"
                                              : "polled: frames and sample path fill a period; bus_pipeline = true overlaps"));
    }
    // Checked here, not when the timer starts: a refused rate leaves the running settings.
    if (!board::pit_makes_rate(static_cast<double>(b.fs_hz))) {
        return bad(range_error("fs_hz", 1000.0f, highest_exact,
                               "the sample timer makes 24 MHz / n only, n whole: 20000, 25000, 40000 .."));
    }
    if (b.n_sensors < 1 || b.n_sensors > AVC_MAX_SENSORS) {
        return bad(range_error("n_sensors", 1.0f, static_cast<float>(AVC_MAX_SENSORS)));
    }
    for (int s = 0; s < b.n_sensors; ++s) {
        if (b.sensor_channel[s] >= b.adc_channels) {
            DeviceError e = range_error("sensor_channel", 0.0f, static_cast<float>(b.adc_channels - 1),
                                        "a channel the ADC converts");
            e.index = s;
            return bad(e);
        }
        for (int t = 0; t < s; ++t) {
            if (b.sensor_channel[t] == b.sensor_channel[s]) {
                DeviceError e = field_error("sensor_channel", "two sensors on one channel");
                e.index = s;
                return bad(e);
            }
        }
    }
    if (!in_range(b.adc_vref_v, 0.5f, 5.0f)) return bad(range_error("adc_vref_v", 0.5f, 5.0f, "V"));
    if (!in_range(b.bias_v, 0.0f, b.adc_vref_v) || b.bias_v == 0.0f || b.bias_v == b.adc_vref_v) {
        return bad(range_error("bias_v", 0.0f, b.adc_vref_v, "V, strictly inside the ADC range"));
    }
    if (!in_range(b.bias_time_s, 0.01f, 3600.0f)) return bad(range_error("bias_time_s", 0.01f, 3600.0f, "s"));
    if (b.log_block_samples < 1 || b.log_block_samples > AVC_LOG_MAX_BLOCK_SAMPLES) {
        return bad(range_error("log_block_samples", 1.0f, static_cast<float>(AVC_LOG_MAX_BLOCK_SAMPLES)));
    }
    if (b.log_sync_blocks < 1 || b.log_sync_blocks > 100000) {
        return bad(range_error("log_sync_blocks", 1.0f, 100000.0f));
    }
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) {
        const avc_channel_info_t& info = b.sensor_info[s];
        DeviceError e;
        if (!is_label(info.name, sizeof(info.name))) {
            e = field_error("sensor_info.name", "letters, digits and _-.+ only, at most 11 of them");
        } else if (!is_label(info.unit, sizeof(info.unit), true)) {
            e = field_error("sensor_info.unit", "printable characters only, at most 7 of them");
        } else if (!(info.volts_per_unit == 0.0f || in_range(info.volts_per_unit, 1e-9f, 1e6f))) {
            e = range_error("sensor_info.volts_per_unit", 1e-9f, 1e6f, "V per unit, or 0 for volts");
        } else {
            continue;
        }
        e.index = s;
        return bad(e);
    }
    for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) {
        if (!is_label(b.actuator_name[a], sizeof(b.actuator_name[a]))) {
            DeviceError e = field_error("actuator_name", "letters, digits and _-.+ only, at most 11 of them");
            e.index = a;
            return bad(e);
        }
    }
    avc_error_t err = make_error(AVC_OK, nullptr);
    if (validate_gearbox(b.gearbox, &err) != AVC_OK) return bad(core_error(err.code, err));
    if (!validate_speed_config(b.speed, error)) return false;  // named board.speed.*
    return true;
}

SampleLoopConfig sample_loop_config(const avc_board_config_t& b) {
    SampleLoopConfig c;
    c.fs_hz = b.fs_hz;
    c.adc_channels = b.adc_channels;
    c.n_sensors = b.n_sensors;
    for (int s = 0; s < AVC_MAX_SENSORS; ++s) c.sensor_channel[s] = b.sensor_channel[s];
    c.adc_vref_v = b.adc_vref_v;
    c.bias_v = b.bias_v;
    c.bias_time_s = b.bias_time_s;
    c.pipelined = b.bus_pipeline != 0;
    return c;
}

}  // namespace avc
