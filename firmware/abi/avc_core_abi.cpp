// C ABI over avc::Controller for the native shared library (host and simulator).
#include "avc_core.h"

#include <new>

#include "avc/app/board_settings.hpp"
#include "avc/app/can_signal.hpp"
#include "avc/app/crc32.hpp"
#include "avc/app/frame_codec.hpp"
#include "avc/app/log_writer.hpp"
#include "avc/controller.hpp"
#include "board_timing.hpp"

#ifndef AVC_BUILD_ID
#define AVC_BUILD_ID "unknown"
#endif
#define AVC_VERSION_STRING "0.1.0+" AVC_BUILD_ID

struct avc_controller {
    avc::Controller impl;
};

namespace {
avc::Controller& impl(avc_controller_t* c) { return c->impl; }
const avc::Controller& impl(const avc_controller_t* c) { return c->impl; }
}  // namespace

extern "C" {

const char* avc_version(void) { return AVC_VERSION_STRING; }

size_t avc_controller_size(void) { return sizeof(avc_controller); }
size_t avc_controller_align(void) { return alignof(avc_controller); }

void avc_controller_init(avc_controller_t* ctrl) {
    // Placement new on caller storage: runs the member initialisers, allocates nothing.
    avc_controller* c = new (static_cast<void*>(ctrl)) avc_controller();
    c->impl.init();
}

void avc_default_config(avc_config_t* cfg) { *cfg = avc::default_config(); }

int32_t avc_validate(const avc_config_t* cfg, const avc_table_t* secondary_path,
                     const avc_table_t* transmissibility, avc_error_t* err) {
    if (cfg == nullptr) {
        if (err != nullptr) *err = avc::make_error(AVC_ERR_NULL, "config");
        return AVC_ERR_NULL;
    }
    return avc::validate(*cfg, secondary_path, transmissibility, err);
}

int32_t avc_configure(avc_controller_t* ctrl, const avc_config_t* cfg,
                      const avc_table_t* secondary_path, const avc_table_t* transmissibility,
                      avc_error_t* err) {
    if (cfg == nullptr) {
        if (err != nullptr) *err = avc::make_error(AVC_ERR_NULL, "config");
        return AVC_ERR_NULL;
    }
    return impl(ctrl).configure(*cfg, secondary_path, transmissibility, err);
}

int32_t avc_set_secondary_path(avc_controller_t* ctrl, const avc_table_t* secondary_path,
                               avc_error_t* err) {
    if (secondary_path == nullptr) {
        if (err != nullptr) *err = avc::make_error(AVC_ERR_TABLE_MISSING, "secondary_path");
        return AVC_ERR_TABLE_MISSING;
    }
    return impl(ctrl).set_secondary_path(*secondary_path, err);
}

void avc_set_rpm(avc_controller_t* ctrl, float rpm) { impl(ctrl).set_rpm(rpm); }
void avc_set_operating_point(avc_controller_t* ctrl, float rpm, int32_t gear) {
    impl(ctrl).set_operating_point(rpm, gear);
}

int32_t avc_set_fixed_frequencies(avc_controller_t* ctrl, const float* hz, int32_t count,
                                  avc_error_t* err) {
    return impl(ctrl).set_fixed_frequencies(hz, count, err);
}

void avc_enable(avc_controller_t* ctrl) { impl(ctrl).enable(); }
void avc_disable(avc_controller_t* ctrl) { impl(ctrl).disable(); }
void avc_clear_faults(avc_controller_t* ctrl) { impl(ctrl).clear_faults(); }

void avc_step(avc_controller_t* ctrl, const float* e, float* u, uint16_t* dac) {
    impl(ctrl).step(e, u, dac);
}

void avc_process_block(avc_controller_t* ctrl, int32_t n, const float* e, float* u,
                       uint16_t* dac) {
    avc::Controller& c = impl(ctrl);
    if (!c.configured()) return;
    const int ns = c.config().n_sensors;
    const int na = c.config().n_actuators;
    for (int32_t k = 0; k < n; ++k) {
        c.step(e + k * ns, u != nullptr ? u + k * na : nullptr,
               dac != nullptr ? dac + k * na : nullptr);
    }
}

void avc_get_coefficients(const avc_controller_t* ctrl, float* out) {
    impl(ctrl).coefficients(out);
}

void avc_get_status(const avc_controller_t* ctrl, avc_status_t* out) { impl(ctrl).status(out); }

void avc_get_config(const avc_controller_t* ctrl, avc_config_t* out) { *out = impl(ctrl).config(); }

int32_t avc_multiplications_per_sample(const avc_controller_t* ctrl) {
    return impl(ctrl).multiplications_per_sample();
}

const char* avc_error_name(int32_t code) { return avc::error_name(code); }

int32_t avc_log_scan(const uint8_t* data, uint64_t size, uint64_t offset, avc_log_scan_t* out) {
    return avc::log_scan(data, size, offset, out) ? 1 : 0;
}

uint32_t avc_crc32(const uint8_t* data, size_t size) { return avc::crc32(data, size); }

size_t avc_encode_frame(const avc_frame_header_t* header, const uint8_t* payload, size_t size, uint8_t* out) {
    return avc::encode_frame(*header, payload, size, out);
}

}  // extern "C"

extern "C" void avc_board_bus_timing(int32_t bus, avc_bus_timing_t* out) {
    const avc::board::LpspiTiming t = bus == 0 ? avc::board::adc_bus_timing() : avc::board::dac_bus_timing();
    *out = avc_bus_timing_t{};
    out->ok = t.ok ? 1 : 0;
    out->mode = t.frame.mode;
    out->prescale = t.prescale;
    out->sckdiv = t.sckdiv;
    out->pcssck = t.pcssck;
    out->sckpcs = t.sckpcs;
    out->dbt = t.dbt;
    out->functional_clock_hz = avc::board::kLpspiClockHz;
    out->input_setup_ns = avc::board::kLpspiInputSetupNs;
    out->margin_ns = avc::board::kTimingMarginNs;
    out->sck_period_ps = t.frame.sck_period_ps;
    out->sck_first_half_ps = t.frame.sck_first_half_ps;
    out->cs_to_first_edge_ps = t.frame.cs_to_first_edge_ps;
    out->last_edge_to_cs_ps = t.frame.last_edge_to_cs_ps;
    out->min_cs_high_ps = t.frame.min_cs_high_ps;
    out->ldac_setup_ns = bus == 0 ? 0u : avc::Mcp4922::kLdacSetupNs;
    out->ldac_pulse_ns = bus == 0 ? 0u : avc::Mcp4922::kLdacPulseNs;
    out->sample_path_cpu_ns = avc::board::kSamplePathCpuNs;
    out->highest_rate_8ch_hz = static_cast<float>(avc::board::highest_sample_rate_hz(8));
    out->highest_pipelined_rate_8ch_hz = static_cast<float>(avc::board::highest_pipelined_rate_hz(8));
    out->highest_exact_rate_8ch_hz = avc::board::highest_pit_rate_hz(avc::board::highest_sample_rate_hz(8));
    out->highest_exact_pipelined_rate_8ch_hz =
        avc::board::highest_pit_rate_hz(avc::board::highest_pipelined_rate_hz(8));
}

extern "C" int32_t avc_sample_rate_exact(double fs_hz) { return avc::board::pit_makes_rate(fs_hz) ? 1 : 0; }

extern "C" uint32_t avc_highest_exact_rate_hz(double limit_hz) { return avc::board::highest_pit_rate_hz(limit_hz); }

extern "C" int32_t avc_table_interpolate(const avc_table_t* table, int32_t rows, int32_t cols, const float* f_hz,
                                         int32_t count, float* re, float* im, avc_error_t* err) {
    static avc::TransferTable<AVC_MAX_SENSORS, AVC_MAX_ACTUATORS> reading;  // 260 KB: not on the stack
    if (err != nullptr) *err = avc::make_error(AVC_OK, nullptr);
    if (table == nullptr || f_hz == nullptr || re == nullptr || im == nullptr || count < 0) {
        if (err != nullptr) *err = avc::make_error(AVC_ERR_RANGE, "table");
        return AVC_ERR_RANGE;
    }
    const int32_t code = avc::validate_table(table, rows, cols, avc::kSecondaryPath, err);
    if (code != AVC_OK) return code;
    reading.load(*table, rows, cols);
    for (int32_t k = 0; k < count; ++k) {
        const avc::GridPosition at = reading.locate(f_hz[k]);
        if (!at.inside) {
            if (err != nullptr) *err = avc::make_error(AVC_ERR_RANGE, "f_hz");
            return AVC_ERR_RANGE;
        }
        for (int32_t r = 0; r < rows; ++r) {
            for (int32_t c = 0; c < cols; ++c) {
                const avc::Complex v = reading.value(at, r, c);
                re[(k * rows + r) * cols + c] = v.re;
                im[(k * rows + r) * cols + c] = v.im;
            }
        }
    }
    return AVC_OK;
}

extern "C" int32_t avc_can_signal_decode(const avc_can_signal_t* signal, const uint8_t* data, uint8_t dlc,
                                         int64_t* raw, float* value) {
    int64_t bits = 0;
    if (signal == nullptr || data == nullptr || !avc::can_signal_raw(*signal, data, dlc, &bits)) return AVC_ERR_RANGE;
    if (raw != nullptr) *raw = bits;
    if (value != nullptr) avc::can_signal_value(*signal, data, dlc, value);
    return AVC_OK;
}

extern "C" int32_t avc_can_signal_check(const avc_can_signal_t* signal, avc_error_t* err) {
    const char* field = "signal";
    if (signal != nullptr && avc::can_signal_valid(*signal, &field)) {
        if (err != nullptr) *err = avc::make_error(AVC_OK, nullptr);
        return AVC_OK;
    }
    if (err != nullptr) *err = avc::make_error(AVC_ERR_RANGE, field);
    return AVC_ERR_RANGE;
}

extern "C" void avc_default_board_config(avc_board_config_t* out) { *out = avc::default_board_config(); }

extern "C" int32_t avc_board_config_check(const avc_board_config_t* board, avc_msg_config_error_t* out) {
    avc::DeviceError e;
    if (board != nullptr && avc::validate_board_config(*board, &e)) {
        if (out != nullptr) *out = avc_msg_config_error_t{};
        return AVC_OK;
    }
    if (board == nullptr) e = avc::field_error("board", "missing");
    if (out != nullptr) avc::pack_error(e, out);
    return AVC_ERR_RANGE;
}
