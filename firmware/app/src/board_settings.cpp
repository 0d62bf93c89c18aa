#include "avc/app/board_settings.hpp"

#include <math.h>

#include "board_timing.hpp"

namespace avc {

namespace {

bool in_range(float x, float lo, float hi) { return isfinite(x) && x >= lo && x <= hi; }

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
    return b;
}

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
        return bad(range_error("fs_hz", 1000.0f, 1.0e6f / static_cast<float>(b.adc_channels),
                               "Hz: the AD7928 converts at most 1 MSPS over all channels"));
    }
    // The polling buses: the frames, the DAC words and the sample path's own time must
    // fit in one period (the controller's time comes on top; late_samples shows it).
    const float highest = static_cast<float>(board::highest_sample_rate_hz(b.adc_channels));
    if (b.fs_hz > highest) {
        return bad(range_error("fs_hz", 1000.0f, floorf(highest),
                               "Hz: the ADC frames, DAC words and sample path take longer than one period"));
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
    return c;
}

}  // namespace avc
