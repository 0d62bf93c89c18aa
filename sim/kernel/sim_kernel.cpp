// Closed-loop kernel: plant, sensor chain, virtual chips and the firmware sample loop.
#include <math.h>
#include <string.h>
#include <sys/random.h>

#include <new>

#include "avc/app/device.hpp"
#include "avc/native/posix_io.hpp"
#include "avc/native/virtual_board.hpp"
#include "avc_sim.h"

struct avc_sim {
    // Firmware side, the same objects the board builds.
    avc::native::VirtualBoard board;
    // Plant.
    avc_sim_plant_t plant{};
    int32_t m = 0, ns = 0, na = 0, sections = 0;
    // Every mode array one cache line longer than the modes: with rows 2 KiB apart the
    // same mode of all 24 arrays fell into two L1 sets (8 ways each), and each sample's
    // pass missed.
    static constexpr int kModeRow = AVC_SIM_MAX_MODES + 16;
    alignas(64) float lr_f[kModeRow];
    alignas(64) float li_f[kModeRow];
    alignas(64) float br_f[AVC_MAX_ACTUATORS][kModeRow];
    alignas(64) float bi_f[AVC_MAX_ACTUATORS][kModeRow];
    alignas(64) float cr_f[AVC_MAX_SENSORS][kModeRow];
    alignas(64) float ci_f[AVC_MAX_SENSORS][kModeRow];
    alignas(64) float zr_f[kModeRow];
    alignas(64) float zi_f[kModeRow];
    // Per section, each coefficient (b0 b1 b2 a1 a2, a0 = 1) and state for all sensors
    // side by side, so one section runs on every sensor at once.
    alignas(64) double sos[AVC_SIM_MAX_SECTIONS][5][AVC_MAX_SENSORS];
    alignas(64) double sos_state[AVC_SIM_MAX_SECTIONS][2][AVC_MAX_SENSORS];
    double chain_out[AVC_MAX_SENSORS];
    avc_sim_faults_t faults{};
    avc_sim_counters_t counters{};
    int64_t sample = 0;
    int64_t enable_sample = 0;
    bool closed_loop = false;
    bool own_speed_source = false;  // the tracker follows edges or frames; rpm[] is ignored
    float last_rpm = -1.0f;
    int32_t rpm_hold = 0;
};

namespace {

constexpr int32_t kRpmUpdateSamples = 20;  // the controller takes a new rpm at 1 kHz (20 kHz loop)

void fail(avc_error_t* err, int32_t code, const char* field) {
    if (err != nullptr) *err = avc::make_error(code, field);
}

// Secondary part: advance the modes with the actuator inputs, then the outputs through
// the conditioning filters. Written as plain loops over separate re/im arrays so the
// compiler vectorises them.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
// By instruction set, not by CPU name: an arch=haswell clone is chosen on Intel's
// Haswell family only and left AMD machines on the SSE2 default.
#define AVC_SIM_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define AVC_SIM_CLONES
#endif

// Up to four sensors' outputs in the pass that advances the modes (z <- lambda z + beta u),
// so each state is loaded once per sample. Real and imaginary products go to separate
// sums: with one sum per sensor each step would wait for two dependent multiply-adds,
// longer than the few loads of four sensors' rows, and the loop would run at that latency.
template <bool kTwoInputs>
inline void modes_to_four_outputs(avc_sim* s, float u0, float u1, double* y) {
    const int32_t m = s->m;
    float* __restrict zr = s->zr_f;
    float* __restrict zi = s->zi_f;
    const float* __restrict lr = s->lr_f;
    const float* __restrict li = s->li_f;
    const float* __restrict b0r = s->br_f[0];
    const float* __restrict b0i = s->bi_f[0];
    const float* __restrict b1r = s->br_f[1];
    const float* __restrict b1i = s->bi_f[1];
    const float* __restrict r0 = s->cr_f[0];
    const float* __restrict r1 = s->cr_f[1];
    const float* __restrict r2 = s->cr_f[2];
    const float* __restrict r3 = s->cr_f[3];
    const float* __restrict i0 = s->ci_f[0];
    const float* __restrict i1 = s->ci_f[1];
    const float* __restrict i2 = s->ci_f[2];
    const float* __restrict i3 = s->ci_f[3];
    float p0 = 0.0f, p1 = 0.0f, p2 = 0.0f, p3 = 0.0f;
    float q0 = 0.0f, q1 = 0.0f, q2 = 0.0f, q3 = 0.0f;
#pragma omp simd reduction(+ : p0, p1, p2, p3, q0, q1, q2, q3)
    for (int32_t i = 0; i < m; ++i) {
        const float a0 = zr[i];
        const float b0 = zi[i];
        const float a = lr[i] * a0 - li[i] * b0 + b0r[i] * u0 + (kTwoInputs ? b1r[i] * u1 : 0.0f);
        const float b = li[i] * a0 + lr[i] * b0 + b0i[i] * u0 + (kTwoInputs ? b1i[i] * u1 : 0.0f);
        zr[i] = a;
        zi[i] = b;
        p0 += r0[i] * a;
        q0 += i0[i] * b;
        p1 += r1[i] * a;
        q1 += i1[i] * b;
        p2 += r2[i] * a;
        q2 += i2[i] * b;
        p3 += r3[i] * a;
        q3 += i3[i] * b;
    }
    y[0] = static_cast<double>(p0 - q0);
    y[1] = static_cast<double>(p1 - q1);
    y[2] = static_cast<double>(p2 - q2);
    y[3] = static_cast<double>(p3 - q3);
}

// Five to eight sensors' outputs in the same pass (rows past n_sensors are zero): one
// sum per sensor, a multiply-add for the real and one for the imaginary product. Their
// chain of two is shorter than the 22 loads a group of modes takes here (24 with two
// actuators), and one pass instead of two (four sensors each) loads the states once and
// reduces eight sums, not sixteen: 10 % of the closed loop's time.
template <bool kTwoInputs>
inline void modes_to_eight_outputs(avc_sim* s, float u0, float u1, double* y) {
    const int32_t m = s->m;
    float* __restrict zr = s->zr_f;
    float* __restrict zi = s->zi_f;
    const float* __restrict lr = s->lr_f;
    const float* __restrict li = s->li_f;
    const float* __restrict b0r = s->br_f[0];
    const float* __restrict b0i = s->bi_f[0];
    const float* __restrict b1r = s->br_f[1];
    const float* __restrict b1i = s->bi_f[1];
    const float* __restrict r0 = s->cr_f[0];
    const float* __restrict r1 = s->cr_f[1];
    const float* __restrict r2 = s->cr_f[2];
    const float* __restrict r3 = s->cr_f[3];
    const float* __restrict r4 = s->cr_f[4];
    const float* __restrict r5 = s->cr_f[5];
    const float* __restrict r6 = s->cr_f[6];
    const float* __restrict r7 = s->cr_f[7];
    const float* __restrict i0 = s->ci_f[0];
    const float* __restrict i1 = s->ci_f[1];
    const float* __restrict i2 = s->ci_f[2];
    const float* __restrict i3 = s->ci_f[3];
    const float* __restrict i4 = s->ci_f[4];
    const float* __restrict i5 = s->ci_f[5];
    const float* __restrict i6 = s->ci_f[6];
    const float* __restrict i7 = s->ci_f[7];
    float p0 = 0.0f, p1 = 0.0f, p2 = 0.0f, p3 = 0.0f, p4 = 0.0f, p5 = 0.0f, p6 = 0.0f, p7 = 0.0f;
#pragma omp simd reduction(+ : p0, p1, p2, p3, p4, p5, p6, p7)
    for (int32_t i = 0; i < m; ++i) {
        const float a0 = zr[i];
        const float b0 = zi[i];
        const float a = lr[i] * a0 - li[i] * b0 + b0r[i] * u0 + (kTwoInputs ? b1r[i] * u1 : 0.0f);
        const float b = li[i] * a0 + lr[i] * b0 + b0i[i] * u0 + (kTwoInputs ? b1i[i] * u1 : 0.0f);
        zr[i] = a;
        zi[i] = b;
        p0 += r0[i] * a;
        p0 -= i0[i] * b;
        p1 += r1[i] * a;
        p1 -= i1[i] * b;
        p2 += r2[i] * a;
        p2 -= i2[i] * b;
        p3 += r3[i] * a;
        p3 -= i3[i] * b;
        p4 += r4[i] * a;
        p4 -= i4[i] * b;
        p5 += r5[i] * a;
        p5 -= i5[i] * b;
        p6 += r6[i] * a;
        p6 -= i6[i] * b;
        p7 += r7[i] * a;
        p7 -= i7[i] * b;
    }
    y[0] = static_cast<double>(p0);
    y[1] = static_cast<double>(p1);
    y[2] = static_cast<double>(p2);
    y[3] = static_cast<double>(p3);
    y[4] = static_cast<double>(p4);
    y[5] = static_cast<double>(p5);
    y[6] = static_cast<double>(p6);
    y[7] = static_cast<double>(p7);
}

AVC_SIM_CLONES
void advance_plant(avc_sim* s, const double* u) {
    // Single precision throughout: rounding the eigenvalues to float moves a mode by
    // about 1e-4 Hz and its damping by 0.05 %, and the recursion error stays near
    // -100 dB of the response (checked against double), far below the ADC's 12 bits.
    const float u0 = static_cast<float>(u[0]);
    const float u1 = s->na > 1 ? static_cast<float>(u[1]) : 0.0f;
    // Rows past n_sensors are zero, and so are their filters.
    alignas(32) double y[AVC_MAX_SENSORS] = {};
    if (s->ns > 4) {
        if (s->na > 1) {
            modes_to_eight_outputs<true>(s, u0, u1, y);
        } else {
            modes_to_eight_outputs<false>(s, u0, u1, y);
        }
    } else if (s->na > 1) {
        modes_to_four_outputs<true>(s, u0, u1, y);
    } else {
        modes_to_four_outputs<false>(s, u0, u1, y);
    }
    // The conditioning filters, every sensor's section j at once (transposed direct form II).
    for (int32_t j = 0; j < s->sections; ++j) {
        const double* __restrict b0 = s->sos[j][0];
        const double* __restrict b1 = s->sos[j][1];
        const double* __restrict b2 = s->sos[j][2];
        const double* __restrict a1 = s->sos[j][3];
        const double* __restrict a2 = s->sos[j][4];
        double* __restrict w0 = s->sos_state[j][0];
        double* __restrict w1 = s->sos_state[j][1];
#pragma omp simd
        for (int32_t k = 0; k < AVC_MAX_SENSORS; ++k) {
            const double v = y[k];
            const double out = b0[k] * v + w0[k];
            w0[k] = b1[k] * v - a1[k] * out + w1[k];
            w1[k] = b2[k] * v - a2[k] * out;
            y[k] = out;
        }
    }
    for (int32_t k = 0; k < s->ns; ++k) s->chain_out[k] = y[k];
}

// The power amplifier's output for a DAC voltage, clipped to its supply.
float amplifier_v(const avc_sim_plant_t& p, float dac_v) {
    const float v = p.amp_gain * dac_v;
    return v < p.amp_min_v ? p.amp_min_v : (v > p.amp_max_v ? p.amp_max_v : v);
}

// One sample period: sensor voltages into the ADC model, the firmware's sample loop,
// the amplifier and the plant. drain: pop the ring here (batch runs); the virtual board
// leaves the ring to its main loop (the device code), as on the board.
bool sample_once(avc_sim* s, const float* primary_row, const float* drive_row, bool drain, avc::SampleRecord* record,
                 float* actuator_row) {
    const avc_sim_plant_t& p = s->plant;
    const int64_t t = s->sample;
    for (int32_t j = 0; j < s->ns; ++j) {
        float v = p.bias_v + primary_row[j] + static_cast<float>(s->chain_out[j]);
        if (s->faults.sensor_fault[j] != AVC_SIM_SENSOR_OK && t >= s->faults.sensor_fault_sample[j]) {
            switch (s->faults.sensor_fault[j]) {
                case AVC_SIM_SENSOR_STUCK_LOW: v = 0.0f; break;
                case AVC_SIM_SENSOR_STUCK_HIGH: v = p.adc_vref_v; break;
                default: v = p.bias_v; break;
            }
        }
        if (v < 0.0f) v = 0.0f;
        if (v > p.adc_vref_v) v = p.adc_vref_v;
        s->board.adc_chip.set_input(p.adc_channel[j], v);
    }
    if (drive_row != nullptr) {
        // The drive goes the firmware's own way: the sample loop's hold codes, written (and,
        // with pipelined buses, latched a sample later) by the interrupt like any output.
        uint16_t codes[2] = {0, 0};
        for (int32_t a = 0; a < s->na; ++a) {
            float c = (p.operating_v + drive_row[a]) / p.amp_gain / p.dac_vref_v * 4096.0f + 0.5f;
            if (c < 0.0f) c = 0.0f;
            if (c > 4095.0f) c = 4095.0f;
            codes[a] = static_cast<uint16_t>(c);
        }
        s->board.loop.request_hold(codes[0], codes[1]);
    }
    s->board.sample(static_cast<uint64_t>(t));
    bool got = false;
    if (drain) {
        while (s->board.queue.pop(*record)) got = true;
    }
    // The amplifier drives the actuators from the DAC outputs (held until the next sample).
    double u[AVC_MAX_ACTUATORS] = {0.0, 0.0};
    for (int32_t a = 0; a < s->na; ++a) {
        const float dac_v = s->board.dac_chip.output_v(a);
        const float v = amplifier_v(p, dac_v);
        if (p.amp_gain * dac_v != v) ++s->counters.amp_clipped_samples;
        const bool dead = s->faults.actuator_dead_sample[a] >= 0 && t >= s->faults.actuator_dead_sample[a];
        u[a] = dead ? 0.0 : static_cast<double>(v - p.operating_v);
        if (actuator_row != nullptr) actuator_row[a] = v - p.operating_v;
    }
    if (p.bus_pipeline && got && actuator_row != nullptr) {
        // Pipelined: what the step commanded (the record's DAC codes, as the board's records
        // pair them with the data the step used), not what is on the pins (a sample older).
        for (int32_t a = 0; a < s->na; ++a) {
            const float dac_v = static_cast<float>(record->dac[a]) / 4096.0f * p.dac_vref_v;  // gain 1x
            actuator_row[a] = amplifier_v(p, dac_v) - p.operating_v;
        }
    }
    advance_plant(s, u);
    ++s->sample;
    return got;
}

}  // namespace

extern "C" {

size_t avc_sim_size(void) { return sizeof(avc_sim); }
size_t avc_sim_align(void) { return alignof(avc_sim); }

int32_t avc_sim_init(avc_sim_t* sim, const avc_sim_plant_t* plant, const avc_sim_faults_t* faults,
                     const avc_config_t* controller, const avc_table_t* secondary_path,
                     const avc_table_t* transmissibility, int64_t enable_sample, avc_error_t* err) {
    avc_sim* s = new (static_cast<void*>(sim)) avc_sim();
    if (plant == nullptr) return fail(err, AVC_ERR_NULL, "plant"), AVC_ERR_NULL;
    if (plant->n_modes < 1 || plant->n_modes > AVC_SIM_MAX_MODES) return fail(err, AVC_ERR_SIZE, "plant.n_modes"), AVC_ERR_SIZE;
    if (plant->n_sensors < 1 || plant->n_sensors > AVC_MAX_SENSORS) return fail(err, AVC_ERR_SIZE, "plant.n_sensors"), AVC_ERR_SIZE;
    if (plant->n_actuators < 1 || plant->n_actuators > AVC_MAX_ACTUATORS) return fail(err, AVC_ERR_SIZE, "plant.n_actuators"), AVC_ERR_SIZE;
    if (plant->n_sections < 0 || plant->n_sections > AVC_SIM_MAX_SECTIONS) return fail(err, AVC_ERR_SIZE, "plant.n_sections"), AVC_ERR_SIZE;
    s->plant = *plant;
    s->m = plant->n_modes;
    s->ns = plant->n_sensors;
    s->na = plant->n_actuators;
    s->sections = plant->n_sections;
    for (int32_t i = 0; i < s->m; ++i) {
        s->lr_f[i] = static_cast<float>(plant->lam_re[i]);
        s->li_f[i] = static_cast<float>(plant->lam_im[i]);
        for (int32_t a = 0; a < s->na; ++a) {
            s->br_f[a][i] = static_cast<float>(plant->beta_re[i * s->na + a]);
            s->bi_f[a][i] = static_cast<float>(plant->beta_im[i * s->na + a]);
        }
        for (int32_t k = 0; k < s->ns; ++k) {
            s->cr_f[k][i] = static_cast<float>(plant->c_re[k * s->m + i]);
            s->ci_f[k][i] = static_cast<float>(plant->c_im[k * s->m + i]);
        }
    }
    for (int32_t k = 0; k < s->ns; ++k) {
        for (int32_t j = 0; j < s->sections; ++j) {
            const double* c = plant->sos + (k * s->sections + j) * 6;
            const double a0 = c[3];
            s->sos[j][0][k] = c[0] / a0;
            s->sos[j][1][k] = c[1] / a0;
            s->sos[j][2][k] = c[2] / a0;
            s->sos[j][3][k] = c[4] / a0;
            s->sos[j][4][k] = c[5] / a0;
        }
        const int32_t ch = plant->adc_channel[k];
        if (ch < 0 || ch > 7) return fail(err, AVC_ERR_INDEX, "plant.adc_channel"), AVC_ERR_INDEX;
    }
    if (faults != nullptr) {
        s->faults = *faults;
    } else {
        for (int a = 0; a < AVC_MAX_ACTUATORS; ++a) s->faults.actuator_dead_sample[a] = -1;
    }
    // The chips on their buses, the firmware's drivers on top: the board's own wiring.
    s->board.wire(8, plant->bias_v);
    s->closed_loop = controller != nullptr;
    if (controller != nullptr) {
        if (controller->n_sensors != s->ns || controller->n_actuators != s->na) {
            return fail(err, AVC_ERR_SIZE, "controller sizes differ from the plant's"), AVC_ERR_SIZE;
        }
        const int32_t code = s->board.controller.configure(*controller, secondary_path, transmissibility, err);
        if (code != AVC_OK) return code;
    }
    avc::SampleLoopConfig lc;
    lc.fs_hz = controller != nullptr ? controller->fs_hz : 20000.0f;
    lc.adc_channels = 8;
    lc.adc_vref_v = plant->adc_vref_v;
    lc.bias_v = plant->bias_v;
    lc.n_sensors = static_cast<uint8_t>(s->ns);
    for (int k = 0; k < s->ns; ++k) lc.sensor_channel[k] = static_cast<uint8_t>(plant->adc_channel[k]);
    lc.pipelined = plant->bus_pipeline != 0;
    s->board.start(lc);
    s->enable_sample = enable_sample;
    if (!s->closed_loop) {
        // Open loop: hold the operating point until a drive sample arrives.
        const uint16_t code = static_cast<uint16_t>(plant->operating_v / plant->amp_gain / plant->dac_vref_v * 4096.0f + 0.5f);
        s->board.dac.write(code, code);
    }
    if (err != nullptr) *err = avc::make_error(AVC_OK, nullptr);
    return AVC_OK;
}

int32_t avc_sim_run(avc_sim_t* sim, int32_t n, const float* primary, const float* rpm, const float* drive,
                    float* sensor_v, float* actuator_v, float* coefficients, float* operating, int32_t decimation,
                    uint8_t* state) {
    avc_sim* s = sim;
    const avc_sim_plant_t& p = s->plant;
    const int32_t ns = s->ns;
    const int32_t na = s->na;
    const float lsb = p.adc_vref_v / 4096.0f;
    const int32_t nh = s->board.controller.configured() ? s->board.controller.config().n_harmonics : 0;
    if (decimation < 1) decimation = 1;
    for (int32_t k = 0; k < n; ++k) {
        const int64_t t = s->sample;
        if (s->closed_loop) {
            if (t == s->enable_sample) s->board.controller.enable();
            // The 1 kHz update runs on the sample count, across calls: a run's result does not
            // depend on how the caller cuts it into calls.
            if (rpm != nullptr && !s->own_speed_source && --s->rpm_hold <= 0) {
                if (rpm[k] != s->last_rpm) {
                    s->board.controller.set_rpm(rpm[k]);
                    s->last_rpm = rpm[k];
                }
                s->rpm_hold = kRpmUpdateSamples;
            }
        }
        avc::SampleRecord record{};
        const bool got = sample_once(s, primary + k * ns, drive != nullptr ? drive + k * na : nullptr, true, &record,
                                     actuator_v != nullptr ? actuator_v + k * na : nullptr);
        if (sensor_v != nullptr) {
            for (int32_t j = 0; j < ns; ++j) {
                const uint16_t code = got ? record.adc[p.adc_channel[j]] : 0;
                sensor_v[k * ns + j] = (static_cast<float>(code) + 0.5f) * lsb - p.bias_v;
            }
        }
        if (state != nullptr) state[k] = got ? record.controller_state : 0;
        if (coefficients != nullptr && nh > 0 && (k % decimation) == 0) {
            s->board.controller.coefficients(coefficients + static_cast<int64_t>(k / decimation) * na * nh * 2);
        }
        if (operating != nullptr && nh > 0 && (k % decimation) == 0) {
            float* row = operating + static_cast<int64_t>(k / decimation) * (2 + nh);
            row[0] = s->board.controller.rpm();
            row[1] = static_cast<float>(s->board.controller.gear());
            s->board.controller.frequencies(row + 2);
        }
    }
    s->counters.samples = static_cast<uint64_t>(s->sample);
    return AVC_OK;
}

int32_t avc_sim_set_modes(avc_sim_t* sim, const double* lam_re, const double* lam_im, const double* beta_re,
                          const double* beta_im) {
    if (lam_re == nullptr || lam_im == nullptr || beta_re == nullptr || beta_im == nullptr) return AVC_ERR_NULL;
    for (int32_t i = 0; i < sim->m; ++i) {
        sim->lr_f[i] = static_cast<float>(lam_re[i]);
        sim->li_f[i] = static_cast<float>(lam_im[i]);
        for (int32_t a = 0; a < sim->na; ++a) {
            sim->br_f[a][i] = static_cast<float>(beta_re[i * sim->na + a]);
            sim->bi_f[a][i] = static_cast<float>(beta_im[i * sim->na + a]);
        }
    }
    return AVC_OK;
}

int32_t avc_sim_advance_plant(avc_sim_t* sim, int32_t n, const double* u, double* last_output) {
    if (u == nullptr) return AVC_ERR_NULL;
    if (n < 0) return AVC_ERR_RANGE;
    for (int32_t k = 0; k < n; ++k) advance_plant(sim, u);
    if (last_output != nullptr) {
        for (int32_t k = 0; k < sim->ns; ++k) last_output[k] = sim->chain_out[k];
    }
    return AVC_OK;
}

void avc_sim_counters(const avc_sim_t* sim, avc_sim_counters_t* out) {
    *out = sim->counters;
    out->adc_frames = sim->board.adc_chip.frames();
    out->adc_protocol_errors = sim->board.adc_chip.protocol_errors();
    out->dac_protocol_errors = sim->board.dac_chip.protocol_errors();
    out->timing_violations = sim->board.adc_chip.timing().total() + sim->board.dac_chip.timing().total();
    out->bus_timeouts = sim->board.loop.status().bus_timeouts;
    out->adc_id_errors = sim->board.adc.id_errors();
    out->dac_words = sim->board.dac_chip.words();
    out->dac_latches = sim->board.dac_chip.latches();
    out->dac_shutdown_words = sim->board.dac_chip.shutdown_words();
    out->missed_ticks = sim->board.loop.status().missed_ticks;
    out->flagged_samples = sim->board.loop.status().flagged_samples;
    out->ring_dropped = sim->board.queue.dropped();
}

void avc_sim_controller_status(const avc_sim_t* sim, avc_status_t* out) { sim->board.controller.status(out); }
int32_t avc_sim_multiplications_per_sample(const avc_sim_t* sim) {
    return sim->board.controller.configured() ? sim->board.controller.multiplications_per_sample() : 0;
}

int32_t avc_sim_set_speed_source(avc_sim_t* sim, const avc_speed_config_t* speed, const avc_gearbox_t* gearbox,
                                 uint32_t can_bus_bitrate, avc_error_t* err) {
    if (speed == nullptr || gearbox == nullptr) return fail(err, AVC_ERR_NULL, "speed"), AVC_ERR_NULL;
    avc::DeviceError e;
    if (!avc::validate_speed_config(*speed, &e)) return fail(err, AVC_ERR_RANGE, e.field), AVC_ERR_RANGE;
    if (avc::validate_gearbox(*gearbox, err) != AVC_OK) return AVC_ERR_RANGE;
    avc::native::VirtualBoard& b = sim->board;
    if (b.controller.configured() && memcmp(&b.controller.config().gearbox, gearbox, sizeof(*gearbox)) != 0) {
        return fail(err, AVC_ERR_RANGE, "gearbox differs from the controller's"), AVC_ERR_RANGE;
    }
    b.can.set_bus_bitrate(can_bus_bitrate);
    const char* field = nullptr;
    if (!b.speed.init(*speed, *gearbox, b.speed_inputs(), &field)) return fail(err, AVC_ERR_RANGE, field), AVC_ERR_RANGE;
    b.loop.attach_speed(&b.speed);
    sim->own_speed_source = speed->source != AVC_SPEED_HOST;
    if (err != nullptr) *err = avc::make_error(AVC_OK, nullptr);
    return AVC_OK;
}

int32_t avc_sim_schedule_edges(avc_sim_t* sim, const double* t_s, int32_t n) {
    int32_t k = 0;
    for (; k < n; ++k) {
        if (!sim->board.tach.schedule(static_cast<uint64_t>(t_s[k] * 1.0e12 + 0.5))) break;
    }
    return k;
}

int32_t avc_sim_schedule_can(avc_sim_t* sim, const avc_sim_can_frame_t* frames, int32_t n) {
    int32_t k = 0;
    for (; k < n; ++k) {
        const avc_sim_can_frame_t& in = frames[k];
        avc::hal::CanFrame f{};
        f.id = in.id;
        f.extended = in.extended;
        f.dlc = in.dlc > 8 ? 8 : in.dlc;
        memcpy(f.data, in.data, sizeof(f.data));
        if (!sim->board.can.schedule(static_cast<uint64_t>(in.t_s * 1.0e12 + 0.5), f)) break;
    }
    return k;
}

void avc_sim_set_gear(avc_sim_t* sim, int32_t gear) {
    avc::native::VirtualBoard& b = sim->board;
    if (b.loop.speed() != nullptr) {
        b.loop.post_operating_point(0.0f, gear, AVC_RPM_GEAR_ONLY);
    } else if (b.controller.configured()) {
        b.controller.set_operating_point(b.controller.rpm(), gear);
    }
}

void avc_sim_restart(avc_sim_t* sim) {
    sim->board.controller.clear_faults();
    sim->board.controller.enable();
}

void avc_sim_speed_status(const avc_sim_t* sim, avc_speed_status_t* out) { sim->board.speed.status(out); }

}  // extern "C"

// ---------------------------------------------------------------- virtual board

namespace {

// The board layer of the virtual board: the sample "timer" is the caller's loop.
class VirtualBoardControl final : public avc::BoardControl {
public:
    void stop_sampling() override { running = false; }
    // The plant is discretised at one rate: the virtual timer runs at that rate only.
    bool start_sampling(float hz) override {
        running = true;
        return hz == plant_fs_hz;
    }
    const char* sample_rate_problem(float hz) override {
        return hz == plant_fs_hz ? nullptr : "the virtual board runs at its start rate only: restart it with --fs";
    }
    uint32_t uptime_ms() override { return static_cast<uint32_t>(static_cast<double>(samples) * 1000.0 / fs_hz); }
    uint32_t random32() override {
        uint32_t x = 0;
        if (getrandom(&x, sizeof(x), 0) != static_cast<ssize_t>(sizeof(x))) x = static_cast<uint32_t>(samples);
        return x;
    }
    float fs_hz = 20000.0f;
    float plant_fs_hz = 20000.0f;
    bool running = true;
    uint64_t samples = 0;
};

}  // namespace

struct avc_vboard {
    avc_sim sim;
    avc::Identifier identifier;
    avc::Device device;
    avc::native::FdLink link;
    avc::native::DirectoryFileStore store;
    VirtualBoardControl control;
    avc::PathTable secondary;
    avc::ScalarTable transmissibility;
    alignas(64) uint8_t log_buffer[1u << 16];
    alignas(64) uint8_t tx_buffer[1u << 16];
    char build[32];
};

extern "C" {

size_t avc_vboard_size(void) { return sizeof(avc_vboard); }
size_t avc_vboard_align(void) { return alignof(avc_vboard); }

int32_t avc_vboard_init(avc_vboard_t* vb, const avc_sim_plant_t* plant, const avc_sim_faults_t* faults, float fs_hz,
                        int32_t link_fd, const char* log_dir, uint32_t serial, const char* build,
                        const avc_board_config_t* initial, avc_error_t* err) {
    avc_vboard* v = new (static_cast<void*>(vb)) avc_vboard();
    const int32_t code = avc_sim_init(&v->sim, plant, faults, nullptr, nullptr, nullptr, 0, err);
    if (code != AVC_OK) return code;
    if (log_dir == nullptr || !v->store.init(log_dir)) return fail(err, AVC_ERR_RANGE, "log_dir"), AVC_ERR_RANGE;
    v->link.attach(link_fd);
    avc_board_config_t board = initial != nullptr ? *initial : avc::default_board_config();
    board.fs_hz = fs_hz;  // the rate the plant was discretised at
    board.n_sensors = static_cast<uint8_t>(plant->n_sensors);
    for (int k = 0; k < plant->n_sensors; ++k) board.sensor_channel[k] = static_cast<uint8_t>(plant->adc_channel[k]);
    board.adc_vref_v = plant->adc_vref_v;
    board.bias_v = plant->bias_v;
    avc::DeviceError board_error;
    if (!avc::validate_board_config(board, &board_error)) {
        // The same limits the board applies (the AD7928's 1 MSPS over all channels, ...).
        if (err != nullptr) {
            *err = avc_error_t{AVC_ERR_RANGE, board_error.index, board_error.field, board_error.has_range ? 1 : 0,
                               board_error.lo, board_error.hi};
        }
        return AVC_ERR_RANGE;
    }
    v->sim.board.loop.init(avc::sample_loop_config(board), v->sim.board.adc, v->sim.board.dac, v->sim.board.controller,
                           v->sim.board.clock, v->sim.board.queue);
    v->control.fs_hz = board.fs_hz;
    v->control.plant_fs_hz = board.fs_hz;
    size_t i = 0;
    for (; build != nullptr && build[i] != '\0' && i + 1 < sizeof(v->build); ++i) v->build[i] = build[i];
    v->build[i] = '\0';
    const avc::DeviceParts parts{&v->sim.board.loop,   &v->sim.board.controller, &v->sim.board.queue,
                                 &v->identifier,       &v->sim.board.adc,        &v->link,
                                 &v->store,            &v->control,              &v->sim.board.speed,
                                 v->sim.board.speed_inputs()};
    const avc::DeviceBuffers buffers{&v->secondary, &v->transmissibility, v->log_buffer, sizeof(v->log_buffer),
                                     v->tx_buffer, sizeof(v->tx_buffer)};
    if (!v->device.init(parts, buffers, avc::DeviceIdentity{"avc-firmware", v->build, "virtual-teensy41", serial}, board)) {
        return fail(err, AVC_ERR_SIZE, "tx_buffer or speed source"), AVC_ERR_SIZE;
    }
    return AVC_OK;
}

int32_t avc_vboard_run(avc_vboard_t* vb, int32_t n, const float* primary, int32_t poll_every) {
    if (poll_every < 1) poll_every = 1;
    for (int32_t k = 0; k < n; ++k) {
        if (vb->control.running) {
            sample_once(&vb->sim, primary + static_cast<int64_t>(k) * vb->sim.ns, nullptr, false, nullptr, nullptr);
            ++vb->control.samples;
        }
        // The main loop runs between interrupts, as often as the board's would.
        if ((k + 1) % poll_every == 0) vb->device.poll();
    }
    return AVC_OK;
}

void avc_vboard_poll(avc_vboard_t* vb) { vb->device.poll(); }
float avc_vboard_fs(const avc_vboard_t* vb) { return vb->control.fs_hz; }
float avc_vboard_rpm(const avc_vboard_t* vb) { return vb->device.rpm(); }
int32_t avc_vboard_gear(const avc_vboard_t* vb) { return vb->device.gear(); }
void avc_vboard_status(const avc_vboard_t* vb, avc_msg_status_t* out) { vb->device.status(out); }
void avc_vboard_shutdown(avc_vboard_t* vb) { vb->device.shutdown(); }
void avc_vboard_counters(const avc_vboard_t* vb, avc_sim_counters_t* out) { avc_sim_counters(&vb->sim, out); }
int32_t avc_vboard_schedule_edges(avc_vboard_t* vb, const double* t_s, int32_t n) {
    return avc_sim_schedule_edges(&vb->sim, t_s, n);
}
int32_t avc_vboard_schedule_can(avc_vboard_t* vb, const avc_sim_can_frame_t* frames, int32_t n) {
    return avc_sim_schedule_can(&vb->sim, frames, n);
}
void avc_vboard_set_can_bus_bitrate(avc_vboard_t* vb, uint32_t bitrate) { vb->sim.board.can.set_bus_bitrate(bitrate); }
void avc_vboard_board_config(const avc_vboard_t* vb, avc_board_config_t* out) { *out = vb->device.board_config(); }

}  // extern "C"
