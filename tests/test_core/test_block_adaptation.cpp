// Block adaptation (update_block > 1) against the per-sample update it replaces: the same
// coefficients when the errors do not depend on the drive (open loop, check_equivalence),
// the same optimum and time constant in closed loop (test_algorithms.cpp), a guard that
// still trips, and phases that stay continuous when the operating point moves in the
// middle of a block.
#include <gtest/gtest.h>

#include <memory>
#include <random>

#include "test_plant.hpp"

namespace {

using namespace avc_test;

avc_config_t simo_config(int ns, int na, int update_block) {
    avc_config_t cfg = avc::default_config();
    cfg.fs_hz = static_cast<float>(kFs);
    cfg.n_sensors = ns;
    cfg.n_actuators = na;
    cfg.algorithm = AVC_ALGO_SIMO;
    cfg.n_harmonics = 3;
    cfg.fixed_hz[0] = 1000.0f;
    cfg.fixed_hz[1] = 2300.0f;
    cfg.fixed_hz[2] = 3700.0f;
    cfg.tau_s = 0.05f;
    cfg.guard_time_s = 10.0f;
    cfg.update_block = update_block;
    return cfg;
}

std::unique_ptr<avc::Controller> configured(const avc_config_t& cfg, const PathTable& table) {
    auto c = make_controller();
    const avc_table_t view = table.view();
    EXPECT_EQ(c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    return c;
}

// A table 100 degrees off diverges; with blocks the guard looks once per block and still
// fades out.
TEST(BlockAdaptation, GuardStillTrips) {
    FirPlant plant(1, 1, 4, kFs);
    plant.tap(0, 0, 0) = 0.4;
    plant.tap(0, 0, 2) = -0.25;
    const double f = 2500.0;
    const std::vector<Tone> tones = {Tone{f, {cd(0.08, -0.05)}}};
    avc_config_t cfg = avc::default_config();
    cfg.fs_hz = static_cast<float>(kFs);
    cfg.n_sensors = 1;
    cfg.n_actuators = 1;
    cfg.fixed_hz[0] = static_cast<float>(f);
    cfg.tau_s = 0.05f;
    cfg.guard_time_s = 0.2f;
    cfg.update_block = 16;
    auto c = configured(cfg, path_table(plant, grid_with(500.0, 5000.0, 100.0, {f}), 100.0));
    run_loop(*c, plant, tones, static_cast<long>(6.0 * kFs));
    avc_status_t st;
    c->status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_DIVERGENCE);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
}

// The operating point moves every 23 samples (as the sample loop posts it every 20), so
// retunes fall inside blocks: the accumulators take their missed samples at the old frequency and
// the pending update its old gains. Cancellation then matches the per-sample controller.
TEST(BlockAdaptation, RetunesInsideBlocksKeepThePhase) {
    const int ns = 2, na = 1;
    FirPlant plant(ns, na, 4, kFs);
    plant.randomise(81);
    const double f = 1000.0;  // 3000 1/min x 20 teeth
    const std::vector<Tone> tones = {Tone{f, {cd(0.05, 0.02), cd(-0.03, 0.04)}}};
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, {f}));
    double residual_db[2] = {0.0, 0.0};
    for (int which = 0; which < 2; ++which) {
        avc_config_t cfg = simo_config(ns, na, which == 0 ? 1 : 8);
        cfg.reference_mode = AVC_REF_RPM;
        cfg.teeth = 20.0f;
        cfg.initial_rpm = 3000.0f;
        cfg.n_harmonics = 1;
        cfg.orders[0] = 1.0f;
        auto c = configured(cfg, table);
        const long n = static_cast<long>(1.5 * kFs);
        std::vector<float> e_log(static_cast<size_t>(n * ns));
        for (long k = 0; k < n; ++k) {
            // 3000 and 3000.003 1/min in turn: a retune every 23 samples (not a whole number
            // of the tone's 20-sample period, so phase the accumulators missed would show).
            if (k % 23 == 0) c->set_operating_point((k / 23) % 2 == 0 ? 3000.0f : 3000.003f, 0);
            float* e = &e_log[static_cast<size_t>(k * ns)];
            plant.output(k, tones, e);
            float u[1];
            c->step(e, u, nullptr);
            plant.push(u);
        }
        double before = 0.0, after = 0.0;
        for (int s = 0; s < ns; ++s) {
            before += std::norm(tones[0].phasor[static_cast<size_t>(s)]);
            after += std::norm(demodulate(channel(e_log, ns, s), n - 4000, 4000, f, kFs));
        }
        residual_db[which] = 10.0 * std::log10(after / before);
    }
    // Two sensors, one actuator: the least-squares optimum, reached either way.
    std::vector<std::vector<cd>> H(static_cast<size_t>(ns));
    for (int s = 0; s < ns; ++s) H[static_cast<size_t>(s)].push_back(plant.response(s, 0, f));
    const Optimum opt = weighted_optimum(H, tones[0].phasor, std::vector<double>(static_cast<size_t>(ns), 1.0));
    double before = 0.0;
    for (const cd& d : tones[0].phasor) before += std::norm(d);
    const double optimum_db = 10.0 * std::log10(opt.cost / before);
    EXPECT_LT(optimum_db, -1.0);
    EXPECT_NEAR(residual_db[0], optimum_db, 0.3);
    EXPECT_NEAR(residual_db[1], optimum_db, 0.3);
}

// Open loop, every algorithm whose errors do not depend on the coefficients: the blocked
// controller against the per-sample one, through what makes a block end early. The
// frequencies change between two samples (every harmonic's gains: the pending samples
// must update with the old ones), a sensor sits at a rail until it fails (the channels
// renumber), switched error moves on every 23 samples, not a whole number of blocks, and
// control stops and starts again in the middle of a block (the new run starts clean).
// Right after each harmonic's update, and right after the frequency change, the
// coefficients must agree (to 2e-5 of the largest they have been: the two sum in another
// order, and the open loop integrates that rounding).
void check_equivalence(int algorithm, int na, int block) {
    const int ns = 4, nh = 3;
    FirPlant plant(ns, na, 3, kFs);
    plant.randomise(91);
    const std::vector<double> tones_a = {1000.0, 2300.0, 3700.0};
    const std::vector<double> tones_b = {1100.0, 2450.0, 3500.0};
    std::vector<double> exact = tones_a;
    exact.insert(exact.end(), tones_b.begin(), tones_b.end());
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, exact));
    avc_config_t cfg = simo_config(ns, na, 1);
    cfg.algorithm = algorithm;
    if (algorithm == AVC_ALGO_SWITCHED) cfg.switch_period_s = 23.0f / static_cast<float>(kFs);
    if (algorithm == AVC_ALGO_MIXED) {
        cfg.mix_group_count = 2;
        cfg.mix_group_mask[0] = 0x3u;
        cfg.mix_group_mask[1] = 0xCu;
        cfg.mix_reference[0] = 0;
        cfg.mix_reference[1] = 2;
    }
    auto every = configured(cfg, table);
    cfg.update_block = block;
    auto blocked = configured(cfg, table);
    std::mt19937 rng(92);
    std::normal_distribution<double> noise(0.0, 0.01);
    const long n = 6000, retune_at = 1500, rail_from = 3000, restart_at = 4601;
    float w1[2 * 2 * 3] = {}, wb[2 * 2 * 3] = {};
    double largest[3] = {1e-9, 1e-9, 1e-9};
    auto agree = [&](int harmonic, long k, const char* when) {
        every->coefficients(w1);
        blocked->coefficients(wb);
        double diff = 0.0;
        for (int a = 0; a < na; ++a) {
            for (int part = 0; part < 2; ++part) {
                const int i = (a * nh + harmonic) * 2 + part;
                largest[harmonic] = std::max(largest[harmonic], std::fabs(static_cast<double>(w1[i])));
                diff = std::max(diff, std::fabs(static_cast<double>(w1[i] - wb[i])));
            }
        }
        const double bound = 2e-5 * largest[harmonic];
        EXPECT_LT(diff, bound) << when << " sample " << k << " harmonic " << harmonic << " block " << block;
        return diff < bound;
    };
    long first = -1;
    int compared = 0;
    for (long k = 0; k < n; ++k) {
        if (k == retune_at) {
            float hz[3] = {1100.0f, 2450.0f, 3500.0f};
            ASSERT_EQ(every->set_fixed_frequencies(hz, 3, nullptr), AVC_OK);
            ASSERT_EQ(blocked->set_fixed_frequencies(hz, 3, nullptr), AVC_OK);
            for (int h = 0; h < nh; ++h) compared += agree(h, k, "after the retune") ? 1 : 0;
        }
        if (k == restart_at) {
            every->disable();
            blocked->disable();
            every->enable();
            blocked->enable();
            first = -1;  // the new run's first update, after its arming
        }
        float e[4];
        const double t = static_cast<double>(k) / kFs;
        for (int s = 0; s < ns; ++s) {
            e[s] = static_cast<float>(0.02 * std::cos(kTwoPi * (k < retune_at ? 1000.0 : 1100.0) * t + s) +
                                      0.01 * std::sin(kTwoPi * 2300.0 * t + 2 * s) + noise(rng));
        }
        if (k >= rail_from) e[3] = 5.0f;  // above the rail: failed after stuck_time_s
        float u[2];
        every->step(e, u, nullptr);
        blocked->step(e, u, nullptr);
        if (first < 0) {
            every->coefficients(w1);
            bool moved = false;
            for (float v : w1) moved = moved || v != 0.0f;
            if (!moved) continue;
            first = k;
        }
        const int position = static_cast<int>((k - first) % block);
        for (int h = position; h < nh; h += block) compared += agree(h, k, "after its update") ? 1 : 0;
    }
    avc_status_t st;
    blocked->status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_SENSOR_FAILED) << "the rail sensor was not dropped";
    EXPECT_GT(compared, 1000);
}

TEST(BlockAdaptation, SimoMatchesThePerSampleUpdateThroughRetunesAndAFailedSensor) {
    for (int block : {4, 8, 13}) check_equivalence(AVC_ALGO_SIMO, 2, block);
}
TEST(BlockAdaptation, SisoMatchesThePerSampleUpdate) { check_equivalence(AVC_ALGO_SISO, 1, 8); }
TEST(BlockAdaptation, SwitchedMatchesThePerSampleUpdateAcrossSwitches) {
    for (int block : {4, 8, 13}) check_equivalence(AVC_ALGO_SWITCHED, 1, block);
}
TEST(BlockAdaptation, MixedMatchesThePerSampleUpdate) {
    for (int block : {4, 13}) check_equivalence(AVC_ALGO_MIXED, 1, block);
}

// With leakage and no error the coefficients only decay: by (1 - mu leakage) per sample,
// so after each update by that power of the samples since the last (mu from the status).
TEST(BlockAdaptation, LeakageDecaysByTheBlocksSamples) {
    const int ns = 2, block = 8;
    FirPlant plant(ns, 1, 3, kFs);
    plant.randomise(95);
    avc_config_t cfg = simo_config(ns, 1, block);
    cfg.n_harmonics = 1;
    cfg.leakage = 50.0f;
    auto c = configured(cfg, path_table(plant, grid_with(500.0, 5000.0, 50.0, {1000.0})));
    const float zero[2] = {0.0f, 0.0f};
    float u[1], w[2];
    long k = 0;
    for (; k < 2000; ++k) {  // arming, then some adaptation to a tone
        const float e[2] = {static_cast<float>(0.05 * std::cos(kTwoPi * 1000.0 * k / kFs)),
                            static_cast<float>(0.03 * std::sin(kTwoPi * 1000.0 * k / kFs))};
        c->step(e, u, nullptr);
    }
    avc_status_t st;
    c->status(&st);
    const double leak = 1.0 - static_cast<double>(st.mu[0]) * 50.0;
    ASSERT_LT(leak, 1.0 - 1e-4);  // a decay a wrong power would show
    // The update falls on every 8th sample: find one, then follow the decay.
    c->coefficients(w);
    double last = std::hypot(w[0], w[1]);
    long at = -1;
    for (long i = 0; i < 3 * block && at < 0; ++i, ++k) {
        c->step(zero, u, nullptr);
        c->coefficients(w);
        if (std::hypot(w[0], w[1]) != last) at = k;
        last = std::hypot(w[0], w[1]);
    }
    ASSERT_GE(at, 0);
    for (int updates = 0; updates < 20; ++updates) {
        for (int i = 0; i < block; ++i) c->step(zero, u, nullptr);
        c->coefficients(w);
        const double now = std::hypot(w[0], w[1]);
        EXPECT_NEAR(now / last, std::pow(leak, block), 1e-6) << updates;
        last = now;
    }
}

// The phasors turn by rotation between readings of the accumulators: with the
// coefficients held (no error), the drive's amplitude stays what it was after a minute
// of samples (a rotation never re-read would drift by percent).
TEST(BlockAdaptation, DriveAmplitudeHoldsOverAMinute) {
    for (int block : {1, 16}) {
        FirPlant plant(1, 1, 2, kFs);
        plant.tap(0, 0, 0) = 0.5;
        avc_config_t cfg = simo_config(1, 1, block);
        cfg.algorithm = AVC_ALGO_SISO;
        cfg.n_harmonics = 1;
        cfg.fixed_hz[0] = 1234.5f;
        auto c = configured(cfg, path_table(plant, grid_with(500.0, 5000.0, 50.0, {1234.5})));
        float u[1];
        for (long k = 0; k < 2000; ++k) {
            const float e[1] = {static_cast<float>(0.05 * std::cos(kTwoPi * 1234.5 * k / kFs))};
            c->step(e, u, nullptr);
        }
        const float zero[1] = {0.0f};
        auto amplitude = [&]() {  // the peak over a few periods
            double peak = 0.0;
            for (int i = 0; i < 200; ++i) {
                c->step(zero, u, nullptr);
                peak = std::max(peak, std::fabs(static_cast<double>(u[0])));
            }
            return peak;
        };
        float w[2];
        for (int i = 0; i < 64; ++i) c->step(zero, u, nullptr);  // the last pending update in
        c->coefficients(w);
        const double expected = std::hypot(w[0], w[1]);
        EXPECT_NEAR(amplitude() / expected, 1.0, 2e-3);
        for (long k = 0; k < static_cast<long>(60.0 * kFs); ++k) c->step(zero, u, nullptr);
        EXPECT_NEAR(amplitude() / expected, 1.0, 2e-3) << "block " << block;
    }
}

// A sensor's stuck count starts again when it comes back inside the rails: at a rail one
// sample short of stuck_time_s, inside for one, at the rail again as long: still in use.
TEST(BlockAdaptation, StuckCountStartsAgainInsideTheRails) {
    FirPlant plant(2, 1, 2, kFs);
    plant.randomise(97);
    avc_config_t cfg = simo_config(2, 1, 8);
    cfg.n_harmonics = 1;
    auto c = configured(cfg, path_table(plant, grid_with(500.0, 5000.0, 50.0, {1000.0})));
    const long stuck = static_cast<long>(std::ceil(cfg.stuck_time_s * kFs - 1e-3));
    float u[1];
    const float inside[2] = {0.01f, 0.01f};
    const float railed[2] = {cfg.sensor_rail_high_v, 0.01f};
    for (long k = 0; k < 1000; ++k) c->step(inside, u, nullptr);
    for (int round = 0; round < 3; ++round) {
        for (long k = 0; k < stuck - 1; ++k) c->step(railed, u, nullptr);
        c->step(inside, u, nullptr);
    }
    avc_status_t st;
    c->status(&st);
    EXPECT_EQ(st.failed_sensors, 0u);
    for (long k = 0; k < stuck; ++k) c->step(railed, u, nullptr);
    c->status(&st);
    EXPECT_EQ(st.failed_sensors, 0b01u);
}

// The variable step's averages count in time, not in updates: after the disturbance
// jumps (the tone's phase reverses at the optimum) the share climbs back within about the
// same time with blocks of 16 as every sample (2 tau_s averages; at the update rate a
// clock of samples would make them 16 times longer).
TEST(BlockAdaptation, VariableStepRecoversInTheSameTime) {
    double recovery_s[2] = {0.0, 0.0};
    for (int which = 0; which < 2; ++which) {
        FirPlant plant(1, 1, 3, kFs);
        plant.tap(0, 0, 0) = 0.4;
        plant.tap(0, 0, 2) = -0.2;
        const double f = 2500.0;
        const std::vector<Tone> before = {Tone{f, {cd(0.2, 0.1)}}};
        const std::vector<Tone> after = {Tone{f, {cd(-0.2, -0.1)}}};
        avc_config_t cfg = simo_config(1, 1, which == 0 ? 1 : 16);
        cfg.algorithm = AVC_ALGO_SISO;
        cfg.n_harmonics = 1;
        cfg.fixed_hz[0] = static_cast<float>(f);
        cfg.tau_s = 0.02f;
        cfg.step_size = AVC_STEP_SIZE_VARIABLE;
        auto c = configured(cfg, path_table(plant, grid_with(500.0, 5000.0, 100.0, {f})));
        std::mt19937 rng(99);
        std::normal_distribution<double> noise(0.0, 0.05);
        const long jump = static_cast<long>(3.0 * kFs);
        avc_status_t st;
        for (long k = 0; k < jump + static_cast<long>(1.0 * kFs); ++k) {
            float e[1], u[1];
            plant.output(k, k < jump ? before : after, e);
            e[0] += static_cast<float>(noise(rng));
            c->step(e, u, nullptr);
            plant.push(u);
            if (k == jump - 1) {
                c->status(&st);
                EXPECT_LT(st.step_scale[0], 0.4f) << "at the optimum the share has fallen";
            }
            if (k >= jump && recovery_s[which] == 0.0) {
                c->status(&st);
                if (st.step_scale[0] > 0.8f) recovery_s[which] = static_cast<double>(k - jump) / kFs;
            }
        }
        EXPECT_GT(recovery_s[which], 0.0) << "block " << cfg.update_block;
    }
    EXPECT_NEAR(recovery_s[1] / recovery_s[0], 1.0, 0.5) << recovery_s[0] << " s every sample, " << recovery_s[1];
}

TEST(BlockAdaptation, BlockLengthHasAPhysicalRange) {
    FirPlant plant(1, 1, 2, kFs);
    plant.tap(0, 0, 0) = 0.5;
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 100.0, {2500.0}));
    const avc_table_t view = table.view();
    auto c = make_controller();
    avc_config_t cfg = avc::default_config();
    cfg.fs_hz = static_cast<float>(kFs);
    cfg.n_sensors = 1;
    cfg.n_actuators = 1;
    cfg.fixed_hz[0] = 2500.0f;
    cfg.tau_s = 0.005f;  // a twentieth of it is 5 samples at 20 kHz
    avc_error_t err{};
    for (int32_t bad : {0, -3, 6, AVC_MAX_UPDATE_BLOCK + 1}) {
        cfg.update_block = bad;
        EXPECT_EQ(c->configure(cfg, &view, nullptr, &err), AVC_ERR_RANGE) << bad;
        EXPECT_STREQ(err.field, "update_block");
        EXPECT_EQ(err.hi, 5.0f);
    }
    cfg.update_block = 5;
    EXPECT_EQ(c->configure(cfg, &view, nullptr, &err), AVC_OK);
    // The raw mu gives no time constant to bound a block by: every sample only.
    cfg.tau_s = 0.0f;
    cfg.mu = 0.01f;
    cfg.update_block = 2;
    EXPECT_EQ(c->configure(cfg, &view, nullptr, &err), AVC_ERR_RANGE);
    EXPECT_STREQ(err.field, "update_block");
    EXPECT_EQ(err.hi, 1.0f);
    cfg.update_block = 1;
    EXPECT_EQ(c->configure(cfg, &view, nullptr, &err), AVC_OK);
    cfg.tau_s = 1.0f;
    cfg.update_block = AVC_MAX_UPDATE_BLOCK + 1;
    EXPECT_EQ(c->configure(cfg, &view, nullptr, &err), AVC_ERR_RANGE);
    EXPECT_EQ(err.hi, static_cast<float>(AVC_MAX_UPDATE_BLOCK));
}

}  // namespace
