// Block adaptation (update_block > 1) against the per-sample update it replaces: the same
// coefficients when the errors do not depend on the drive (open loop), the same optimum
// and time constant in closed loop (test_algorithms.cpp), a guard that still trips, and
// phases that stay continuous when the operating point moves in the middle of a block.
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

// Open loop, the errors a fixed sequence: a harmonic's update over a block is the sum of
// the per-sample updates it replaces, so right after harmonic n's update its coefficients
// equal the per-sample controller's (the rotated phasors differ from the table's by
// about 1e-5 over a block: the tolerance).
TEST(BlockAdaptation, UpdateIsTheSumOfThePerSampleUpdates) {
    const int ns = 3, na = 2, block = 8;
    FirPlant plant(ns, na, 3, kFs);
    plant.randomise(71);
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, {1000.0, 2300.0, 3700.0}));
    auto every = configured(simo_config(ns, na, 1), table);
    auto blocked = configured(simo_config(ns, na, block), table);
    std::mt19937 rng(72);
    std::normal_distribution<double> noise(0.0, 0.01);
    const int nh = 3;
    float w_every[2 * 2 * 3], w_blocked[2 * 2 * 3];
    long first = -1;  // the first sample that adapted
    int compared = 0;
    for (long k = 0; k < 4000; ++k) {
        float e[3];
        for (int s = 0; s < ns; ++s) {
            const double t = static_cast<double>(k) / kFs;
            e[s] = static_cast<float>(0.02 * std::cos(kTwoPi * 1000.0 * t + s) + 0.01 * std::sin(kTwoPi * 2300.0 * t) +
                                      noise(rng));
        }
        float u[2];
        every->step(e, u, nullptr);
        blocked->step(e, u, nullptr);
        every->coefficients(w_every);
        blocked->coefficients(w_blocked);
        if (first < 0) {
            bool moved = false;
            for (float v : w_every) moved = moved || v != 0.0f;
            if (!moved) continue;
            first = k;
        }
        const int n = static_cast<int>((k - first) % block);
        if (n >= nh) continue;
        double peak = 0.0, diff = 0.0;
        for (int a = 0; a < na; ++a) {
            for (int part = 0; part < 2; ++part) {
                const int i = (a * nh + n) * 2 + part;
                peak = std::max(peak, std::fabs(static_cast<double>(w_every[i])));
                diff = std::max(diff, std::fabs(static_cast<double>(w_every[i] - w_blocked[i])));
            }
        }
        ASSERT_GT(peak, 0.0);
        EXPECT_LT(diff, 1e-4 * peak + 1e-9) << "sample " << k << " harmonic " << n;
        ++compared;
    }
    EXPECT_GT(first, 0);
    EXPECT_GT(compared, 1000);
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

// The operating point moves every 20 samples (as the sample loop posts it), so retunes
// fall inside blocks: the accumulators take their missed samples at the old frequency and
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
            // 3000 and 3000.003 1/min in turn: a retune every 20 samples, 13 blocks of 8 in 5.
            if (k % 20 == 0) c->set_operating_point((k / 20) % 2 == 0 ? 3000.0f : 3000.003f, 0);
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
    cfg.tau_s = 1.0f;
    cfg.update_block = AVC_MAX_UPDATE_BLOCK + 1;
    EXPECT_EQ(c->configure(cfg, &view, nullptr, &err), AVC_ERR_RANGE);
    EXPECT_EQ(err.hi, static_cast<float>(AVC_MAX_UPDATE_BLOCK));
}

}  // namespace
