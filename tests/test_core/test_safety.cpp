// Output limits, anti-windup, configuration validation, NaN faults, failed sensors,
// harmonic switch-off and multiplication counts (docs/CONTROL.md sections 1, 3, 4, 6).
#include <gtest/gtest.h>

#include <cstring>
#include <limits>
#include <memory>

#include "test_plant.hpp"

namespace {

using namespace avc_test;

struct Bench {
    FirPlant plant;
    std::vector<Tone> tones;
    PathTable table;
    avc_config_t cfg;
};

Bench bench(int ns, double disturbance = 0.05) {
    Bench b{FirPlant(ns, 1, 4, kFs), {}, {}, avc::default_config()};
    b.plant.randomise(7);
    b.tones = {Tone{2500.0, std::vector<cd>(static_cast<size_t>(ns), cd(disturbance, -0.5 * disturbance))}};
    b.table = path_table(b.plant, grid_with(500.0, 5000.0, 50.0, {2500.0}));
    b.cfg.n_sensors = ns;
    b.cfg.fixed_hz[0] = 2500.0f;
    b.cfg.tau_s = 0.05f;
    b.cfg.sensor_rail_low_v = -100.0f;
    b.cfg.sensor_rail_high_v = 100.0f;
    return b;
}

// A disturbance far beyond the actuator's reach: the drive stays inside the DAC and
// voltage limits at every sample, and the coefficients stop at the limit instead of
// winding up, in the direction of the unconstrained optimum (SISO: a radial projection).
TEST(Limits, OutputStaysInsideTheLimitsAndCoefficientsDoNotWindUp) {
    Bench b = bench(1, 40.0);  // needs far more than 60 V
    b.cfg.v_dc = 60.0f;
    b.cfg.v_min = 10.0f;
    b.cfg.v_max = 100.0f;
    auto c = make_controller();
    const avc_table_t view = b.table.view();
    ASSERT_EQ(c->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    const long n = static_cast<long>(2.0 * kFs);
    LoopRun r = run_loop(*c, b.plant, b.tones, n);
    const double codes_per_volt = 4096.0 / (45.0 * 3.3);  // MCP4922: VOUT = VREF x D / 4096
    for (long k = 0; k < n; ++k) {
        const double u = r.u[static_cast<size_t>(k)];
        const double volts_from_code = r.dac[static_cast<size_t>(k)] / codes_per_volt;
        ASSERT_GE(60.0 + u, 10.0 - 1e-4);
        ASSERT_LE(60.0 + u, 100.0 + 1e-4);
        ASSERT_GE(volts_from_code, 10.0 - 1e-9);
        ASSERT_LE(volts_from_code, 100.0 + 1e-9);
    }
    float w[2];
    c->coefficients(w);
    const double amplitude = std::hypot(w[0], w[1]);
    // The peak bound is the nearer limit: min(100 - 60, 60 - 10) = 40 V, quantised to DAC codes.
    EXPECT_LE(amplitude, 40.0 + 0.05);
    EXPECT_GT(amplitude, 39.0);
    const cd optimum = -b.tones[0].phasor[0] / b.plant.response(0, 0, 2500.0);
    const double angle = std::arg(cd(w[0], -w[1]) / optimum);
    EXPECT_LT(std::fabs(angle), 0.02);
    avc_status_t st;
    c->status(&st);
    EXPECT_EQ(st.saturated, 1u);
    // Keep running: the coefficients must not creep past the limit.
    run_loop(*c, b.plant, b.tones, n, n);
    c->coefficients(w);
    EXPECT_LE(std::hypot(w[0], w[1]), 40.0 + 0.05);
}

struct BadCase {
    const char* name;
    void (*mutate)(avc_config_t&, PathTable&);
    int32_t code;
    const char* field;
};

const BadCase kBadCases[] = {
    {"too many sensors", [](avc_config_t& c, PathTable&) { c.n_sensors = 9; }, AVC_ERR_SIZE, "n_sensors"},
    {"no actuator", [](avc_config_t& c, PathTable&) { c.n_actuators = 0; }, AVC_ERR_SIZE, "n_actuators"},
    {"nine harmonics", [](avc_config_t& c, PathTable&) { c.n_harmonics = 9; }, AVC_ERR_SIZE, "n_harmonics"},
    {"unknown algorithm", [](avc_config_t& c, PathTable&) { c.algorithm = 7; }, AVC_ERR_UNKNOWN_MODE, "algorithm"},
    {"tone above 0.45 fs", [](avc_config_t& c, PathTable&) { c.fs_hz = 10000.0f; c.fixed_hz[0] = 4600.0f; }, AVC_ERR_FREQUENCY, "fixed_hz"},
    {"tone outside table", [](avc_config_t& c, PathTable&) { c.fixed_hz[0] = 400.0f; }, AVC_ERR_FREQUENCY, "fixed_hz"},
    {"negative mu", [](avc_config_t& c, PathTable&) { c.tau_s = 0.0f; c.mu = -1e-3f; }, AVC_ERR_STEP_SIZE, "mu"},
    {"negative tau", [](avc_config_t& c, PathTable&) { c.tau_s = -0.1f; }, AVC_ERR_STEP_SIZE, "tau_s"},
    {"NaN tau", [](avc_config_t& c, PathTable&) { c.tau_s = std::numeric_limits<float>::quiet_NaN(); }, AVC_ERR_NOT_FINITE, "tau_s"},
    {"negative leakage", [](avc_config_t& c, PathTable&) { c.leakage = -1.0f; }, AVC_ERR_STEP_SIZE, "leakage"},
    {"table not increasing", [](avc_config_t&, PathTable& t) { t.freqs[5] = t.freqs[4]; }, AVC_ERR_TABLE_ORDER, "secondary_path.freqs_hz"},
    {"NaN in table", [](avc_config_t&, PathTable& t) { t.re[3] = std::numeric_limits<float>::quiet_NaN(); }, AVC_ERR_NOT_FINITE, "secondary_path.values"},
    {"one-point table", [](avc_config_t&, PathTable& t) { t.freqs.resize(1); }, AVC_ERR_SIZE, "secondary_path.n_points"},
    {"SISO sensor out of range", [](avc_config_t& c, PathTable&) { c.siso_sensor = 1; }, AVC_ERR_INDEX, "siso_sensor"},
    {"switch order repeats", [](avc_config_t& c, PathTable&) { c.algorithm = AVC_ALGO_SWITCHED; c.n_sensors = 1; c.switch_count = 1; c.switch_order[0] = 3; }, AVC_ERR_INDEX, "switch_order"},
    {"switching every sample", [](avc_config_t& c, PathTable&) { c.algorithm = AVC_ALGO_SWITCHED; c.switch_period_s = 1.0f / 20000.0f; }, AVC_ERR_RANGE, "switch_period_s"},
    {"empty mix group", [](avc_config_t& c, PathTable&) { c.algorithm = AVC_ALGO_MIXED; c.mix_group_count = 1; c.mix_group_mask[0] = 0; }, AVC_ERR_INDEX, "mix_group_mask"},
    {"bad mix sign", [](avc_config_t& c, PathTable&) { c.algorithm = AVC_ALGO_MIXED; c.mix_group_count = 1; c.mix_group_mask[0] = 1; c.mix_sign_mode = AVC_MIX_SIGNS_GIVEN; c.mix_signs[0][0] = 0.5f; }, AVC_ERR_RANGE, "mix_signs"},
    {"projected without transmissibility", [](avc_config_t& c, PathTable&) { c.algorithm = AVC_ALGO_PROJECTED; }, AVC_ERR_TABLE_MISSING, "transmissibility"},
    {"all weights zero", [](avc_config_t& c, PathTable&) { c.weight_mode = AVC_WEIGHTS_GIVEN; c.weights[0] = 0.0f; }, AVC_ERR_RANGE, "weights"},
    {"v_dc above v_max", [](avc_config_t& c, PathTable&) { c.v_dc = 130.0f; }, AVC_ERR_RANGE, "v_dc"},
    {"zero amplifier gain", [](avc_config_t& c, PathTable&) { c.amp_gain = 0.0f; }, AVC_ERR_RANGE, "amp_gain"},
};

// A bad configuration is rejected with its code and field, and the controller goes on
// exactly as a twin that never saw it: the same outputs, sample for sample.
TEST(Config, BadConfigurationsAreRejectedAndTheRunningOneStays) {
    for (const BadCase& bad : kBadCases) {
        Bench b = bench(1);
        auto c = make_controller();
        auto twin = make_controller();
        const avc_table_t view = b.table.view();
        ASSERT_EQ(c->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
        ASSERT_EQ(twin->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
        c->enable();
        twin->enable();
        FirPlant p2 = b.plant;
        run_loop(*c, b.plant, b.tones, 2000);
        run_loop(*twin, p2, b.tones, 2000);

        avc_config_t cfg = b.cfg;
        PathTable table = b.table;
        bad.mutate(cfg, table);
        avc_table_t bad_view = table.view();
        avc_error_t err = avc::make_error(AVC_OK, nullptr);
        EXPECT_EQ(c->configure(cfg, &bad_view, nullptr, &err), bad.code) << bad.name;
        EXPECT_EQ(err.code, bad.code) << bad.name;
        ASSERT_NE(err.field, nullptr) << bad.name;
        EXPECT_STREQ(err.field, bad.field) << bad.name;

        LoopRun r1 = run_loop(*c, b.plant, b.tones, 4000, 2000);
        LoopRun r2 = run_loop(*twin, p2, b.tones, 4000, 2000);
        EXPECT_EQ(0, std::memcmp(r1.u.data(), r2.u.data(), r1.u.size() * sizeof(float))) << bad.name;
    }
}

TEST(Config, ErrorNamesTheIndexInATable) {
    Bench b = bench(1);
    b.table.freqs[7] = b.table.freqs[6] - 1.0f;
    auto c = make_controller();
    const avc_table_t view = b.table.view();
    avc_error_t err{};
    EXPECT_EQ(c->configure(b.cfg, &view, nullptr, &err), AVC_ERR_TABLE_ORDER);
    EXPECT_EQ(err.index, 7);
    EXPECT_FALSE(c->configured());
}

void expect_fades_on_bad_input(float bad_value) {
    Bench b = bench(1);
    auto c = make_controller();
    const avc_table_t view = b.table.view();
    ASSERT_EQ(c->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    run_loop(*c, b.plant, b.tones, 10000);
    float w[2];
    c->coefficients(w);
    ASSERT_GT(std::hypot(w[0], w[1]), 0.01);
    float e[1] = {bad_value};
    float u[1];
    c->step(e, u, nullptr);
    avc_status_t st;
    c->status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_NOT_FINITE_INPUT);
    EXPECT_EQ(st.state, AVC_STATE_FADING);
    EXPECT_TRUE(std::isfinite(u[0]));
    // Within the fade time (50 ms) the output is zero and the coefficients are reset.
    LoopRun r = run_loop(*c, b.plant, b.tones, static_cast<long>(0.05 * kFs) + 2, 10001);
    EXPECT_EQ(r.u.back(), 0.0f);
    c->coefficients(w);
    EXPECT_EQ(w[0], 0.0f);
    c->status(&st);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
}

TEST(Faults, NanInputFadesOutAndResets) { expect_fades_on_bad_input(std::numeric_limits<float>::quiet_NaN()); }
TEST(Faults, InfInputFadesOutAndResets) { expect_fades_on_bad_input(std::numeric_limits<float>::infinity()); }

// A sensor stuck at a rail is dropped; SIMO goes on with the others and reaches their
// least-squares optimum.
TEST(Faults, StuckSensorIsDroppedAndTheOthersReachTheirOptimum) {
    const int ns = 3;
    FirPlant plant(ns, 1, 4, kFs);
    plant.randomise(17);
    const std::vector<cd> d = {cd(0.05, 0.02), cd(-0.03, 0.04), cd(0.01, -0.06)};
    std::vector<Tone> tones = {Tone{2500.0, d}};
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, {2500.0}));
    avc_config_t cfg = avc::default_config();
    cfg.n_sensors = ns;
    cfg.algorithm = AVC_ALGO_SIMO;
    cfg.fixed_hz[0] = 2500.0f;
    cfg.tau_s = 0.05f;
    auto c = make_controller();
    const avc_table_t view = table.view();
    ASSERT_EQ(c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    const long n = static_cast<long>(1.5 * kFs);
    std::vector<float> e_log;
    for (long k = 0; k < n; ++k) {
        float e[3], u[1];
        plant.output(k, tones, e);
        e[1] = -1.65f;  // ADC code 0: the charge amp's output sits at the low rail
        for (int s = 0; s < ns; ++s) e_log.push_back(e[s]);
        c->step(e, u, nullptr);
        plant.push(u);
    }
    avc_status_t st;
    c->status(&st);
    EXPECT_EQ(st.failed_sensors, 0b010u);
    EXPECT_TRUE(st.faults & AVC_FAULT_SENSOR_FAILED);
    EXPECT_EQ(st.state, AVC_STATE_RUNNING);
    const std::vector<std::vector<cd>> H = {{plant.response(0, 0, 2500.0)}, {plant.response(2, 0, 2500.0)}};
    const Optimum opt = weighted_optimum(H, {d[0], d[2]}, {1.0, 1.0});
    const cd e0 = demodulate(channel(e_log, ns, 0), n - 2000, 2000, 2500.0, kFs);
    const cd e2 = demodulate(channel(e_log, ns, 2), n - 2000, 2000, 2500.0, kFs);
    EXPECT_NEAR(db((std::norm(e0) + std::norm(e2)) / opt.cost), 0.0, 0.1);
    EXPECT_EQ(c->multiplications_per_sample(), 2 * 2 + 6);  // two sensors left
}

TEST(Faults, LosingTheOnlySensorFadesOut) {
    Bench b = bench(1);
    b.cfg.sensor_rail_low_v = -1.65f;
    b.cfg.sensor_rail_high_v = 0.85f;
    auto c = make_controller();
    const avc_table_t view = b.table.view();
    ASSERT_EQ(c->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    run_loop(*c, b.plant, b.tones, 4000);
    float e[1] = {0.85f};
    float u[1];
    for (int k = 0; k < static_cast<int>(0.02 * kFs) + static_cast<int>(0.05 * kFs) + 2; ++k) c->step(e, u, nullptr);
    avc_status_t st;
    c->status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_NO_ERROR_SENSOR);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
    EXPECT_EQ(u[0], 0.0f);
}

// A harmonic above 0.45 fs is switched off, not aliased; it comes back when the rpm drops.
TEST(Reference, HarmonicAboveNyquistMarginIsSwitchedOff) {
    FirPlant plant(1, 1, 4, kFs);
    plant.randomise(3);
    const PathTable table = path_table(plant, grid_with(100.0, 9900.0, 50.0, {}));
    avc_config_t cfg = avc::default_config();
    cfg.reference_mode = AVC_REF_RPM;
    cfg.teeth = 30.0f;
    cfg.n_harmonics = 3;
    cfg.initial_rpm = 6000.0f;  // 3000, 6000, 9000 Hz: the third is above 9000 = 0.45 fs
    auto c = make_controller();
    const avc_table_t view = table.view();
    ASSERT_EQ(c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    avc_status_t st;
    c->status(&st);
    EXPECT_EQ(st.active_harmonics, 0b011u);
    c->set_rpm(5000.0f);  // 7500 Hz for the third
    c->status(&st);
    EXPECT_EQ(st.active_harmonics, 0b111u);
    EXPECT_FLOAT_EQ(st.frequencies_hz[2], 7500.0f);
}

// Counts per actuator and harmonic as implemented (see controller.cpp): SISO and
// switched 8, SIMO 2 ns + 6, mixed n_mix + 2 G + 6, two more each with leakage.
TEST(Counts, MultiplicationsFollowTheLoopStructure) {
    Bench b = bench(7);
    b.cfg.n_harmonics = 4;
    b.cfg.n_actuators = 2;
    for (int n = 0; n < 4; ++n) b.cfg.fixed_hz[n] = 1000.0f + 500.0f * n;
    PathTable t;
    for (double f : grid_with(500.0, 5000.0, 500.0, {})) {
        t.freqs.push_back(static_cast<float>(f));
        for (int k = 0; k < 14; ++k) {
            t.re.push_back(0.1f);
            t.im.push_back(0.0f);
        }
    }
    const avc_table_t view = t.view();
    auto c = make_controller();
    b.cfg.algorithm = AVC_ALGO_SIMO;
    ASSERT_EQ(c->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
    EXPECT_EQ(c->multiplications_per_sample(), 4 * 2 * (2 * 7 + 6));
    b.cfg.algorithm = AVC_ALGO_SISO;
    ASSERT_EQ(c->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
    EXPECT_EQ(c->multiplications_per_sample(), 4 * 2 * 8);
    b.cfg.leakage = 1e-3f;
    ASSERT_EQ(c->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
    EXPECT_EQ(c->multiplications_per_sample(), 4 * 2 * 10);
    b.cfg.leakage = 0.0f;
    b.cfg.algorithm = AVC_ALGO_MIXED;
    b.cfg.mix_group_count = 1;
    b.cfg.mix_group_mask[0] = 0b1111;
    ASSERT_EQ(c->configure(b.cfg, &view, nullptr, nullptr), AVC_OK);
    EXPECT_EQ(c->multiplications_per_sample(), 4 * (4 + 2 * (2 + 6)));
}

}  // namespace

namespace {

// A run-up: the tone's frequency and level rise together (level x4 in 2 s). With the
// guard re-taking its reference as the operating point moves, a correct controller is
// never stopped; with a fixed reference (re-take off) the rising level trips it.
uint32_t run_up_faults(float retake_fraction) {
    // Two sensors, one actuator: the optimum leaves a residual that grows with the tone.
    FirPlant plant(2, 1, 4, kFs);
    plant.randomise(9);
    const PathTable table = path_table(plant, grid_with(200.0, 5000.0, 25.0, {}));
    avc_config_t cfg = avc::default_config();
    cfg.n_sensors = 2;
    cfg.algorithm = AVC_ALGO_SIMO;
    cfg.reference_mode = AVC_REF_RPM;
    cfg.teeth = 20.0f;
    cfg.initial_rpm = 3000.0f;
    cfg.tau_s = 0.05f;
    cfg.sensor_rail_low_v = -100.0f;
    cfg.sensor_rail_high_v = 100.0f;
    cfg.guard_retake_fraction = retake_fraction;
    auto c = make_controller();
    const avc_table_t view = table.view();
    EXPECT_EQ(c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    double phase = 0.0;
    const long n = static_cast<long>(3.0 * kFs);
    for (long k = 0; k < n; ++k) {
        const double t = static_cast<double>(k) / kFs;
        const double ramp = t < 0.5 ? 0.0 : std::min(1.0, (t - 0.5) / 2.0);
        const double rpm = 3000.0 + 600.0 * ramp;
        if (k % 20 == 0) c->set_rpm(static_cast<float>(rpm));
        phase += kTwoPi * rpm / 60.0 * 20.0 / kFs;
        float e[2], u[1];
        plant.output(k, {}, e);
        const double level = 0.02 * (1.0 + 3.0 * ramp);
        e[0] += static_cast<float>(level * std::cos(phase));
        e[1] += static_cast<float>(level * std::sin(phase + 0.7));
        c->step(e, u, nullptr);
        plant.push(u);
    }
    avc_status_t st;
    c->status(&st);
    return st.faults;
}

TEST(Guard, RetakesItsReferenceDuringARunUp) {
    EXPECT_EQ(run_up_faults(0.005f), 0u);
    EXPECT_TRUE(run_up_faults(0.0f) & AVC_FAULT_DIVERGENCE);
}

}  // namespace
