// The FxLMS family against independent expectations: least-squares optima computed
// here from the plant, analytic convergence rates, and mixed-error residuals.
#include <gtest/gtest.h>

#include <memory>

#include "test_plant.hpp"

namespace {

using namespace avc_test;

avc_config_t base_config(int ns, int na) {
    avc_config_t cfg = avc::default_config();
    cfg.fs_hz = static_cast<float>(kFs);
    cfg.n_sensors = ns;
    cfg.n_actuators = na;
    cfg.guard_time_s = 10.0f;  // tests of convergence must not be cut short by the guard
    return cfg;
}

std::vector<cd> random_phasors(int ns, unsigned seed, double scale = 0.05) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> g(0.0, scale);
    std::vector<cd> d;
    for (int s = 0; s < ns; ++s) d.emplace_back(g(rng), g(rng));
    return d;
}

std::vector<std::vector<cd>> paths_at(const FirPlant& p, double f) {
    std::vector<std::vector<cd>> H(static_cast<size_t>(p.sensors()));
    for (int s = 0; s < p.sensors(); ++s) {
        for (int a = 0; a < p.actuators(); ++a) H[static_cast<size_t>(s)].push_back(p.response(s, a, f));
    }
    return H;
}

// Residual phasors per sensor at f over the last `window` samples of a run.
std::vector<cd> residuals(const LoopRun& r, int ns, long n, long window, double f) {
    std::vector<cd> out;
    for (int s = 0; s < ns; ++s) out.push_back(demodulate(channel(r.e, ns, s), n - window, window, f, kFs));
    return out;
}

double weighted(const std::vector<cd>& e, const std::vector<double>& b) {
    double sum = 0.0;
    for (size_t s = 0; s < e.size(); ++s) sum += b[s] * std::norm(e[s]);
    return sum;
}

// SIMO/MIMO with exact paths reaches the weighted least-squares optimum at every
// harmonic at once (three rpm-synchronous orders), for each weighting.
void check_simo_optimum(int na, int weight_mode, unsigned seed, int update_block = 1) {
    const int ns = 7;
    FirPlant plant(ns, na, 6, kFs);
    plant.randomise(seed);
    // 3000 rpm x 20 teeth: orders 1, 2, 3 give 1000, 2000, 3000 Hz.
    const std::vector<double> f = {1000.0, 2000.0, 3000.0};
    // Disturbances mostly within reach of the actuators (d = -H U0 + residue), so that
    // the optimum is a large reduction and doing nothing cannot pass.
    std::vector<Tone> tones;
    for (size_t n = 0; n < f.size(); ++n) {
        const auto H = paths_at(plant, f[n]);
        const std::vector<cd> u0 = random_phasors(na, seed + 7 * static_cast<unsigned>(n), 0.2);
        std::vector<cd> d = random_phasors(ns, seed + 11 * static_cast<unsigned>(n), 0.01);
        for (int s = 0; s < ns; ++s) {
            for (int a = 0; a < na; ++a) d[static_cast<size_t>(s)] -= H[static_cast<size_t>(s)][static_cast<size_t>(a)] * u0[static_cast<size_t>(a)];
        }
        tones.push_back(Tone{f[n], d});
    }
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, f));

    avc_config_t cfg = base_config(ns, na);
    cfg.algorithm = AVC_ALGO_SIMO;
    cfg.reference_mode = AVC_REF_RPM;
    cfg.teeth = 20.0f;
    cfg.initial_rpm = 3000.0f;
    cfg.n_harmonics = 3;
    cfg.tau_s = 0.05f;
    cfg.weight_mode = weight_mode;
    cfg.update_block = update_block;
    std::mt19937 rng(seed + 5);
    std::uniform_real_distribution<double> uni(0.2, 2.0);
    for (int s = 0; s < ns; ++s) cfg.weights[s] = static_cast<float>(uni(rng));

    auto c = make_controller();
    const avc_table_t view = table.view();
    ASSERT_EQ(c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    const long n = static_cast<long>(kFs * (na == 1 ? 1.5 : 4.0));
    LoopRun r = run_loop(*c, plant, tones, n);

    for (size_t h = 0; h < f.size(); ++h) {
        const auto H = paths_at(plant, f[h]);
        std::vector<double> b(static_cast<size_t>(ns), 1.0);
        if (weight_mode == AVC_WEIGHTS_GIVEN) {
            for (int s = 0; s < ns; ++s) b[static_cast<size_t>(s)] = cfg.weights[s];
        } else if (weight_mode == AVC_WEIGHTS_PATH) {
            // Eq. 6.11 with A_s = sqrt(sum_a |H_sa|^2).
            double sum = 0.0;
            std::vector<double> A;
            for (int s = 0; s < ns; ++s) {
                double a2 = 0.0;
                for (int a = 0; a < na; ++a) a2 += std::norm(H[static_cast<size_t>(s)][static_cast<size_t>(a)]);
                A.push_back(std::sqrt(a2));
                sum += a2;
            }
            for (int s = 0; s < ns; ++s) b[static_cast<size_t>(s)] = A[static_cast<size_t>(s)] / sum;
        }
        const Optimum opt = weighted_optimum(H, tones[h].phasor, b);
        const double before = weighted(tones[h].phasor, b);
        const double after = weighted(residuals(r, ns, n, 2000, f[h]), b);
        // The optimum is a real reduction here, and the controller reaches it.
        EXPECT_LT(db(opt.cost / before), -10.0) << "harmonic " << h;
        EXPECT_NEAR(db(after / opt.cost), 0.0, 0.1) << "harmonic " << h << " f " << f[h];
        float w[2 * 2 * 3];
        c->coefficients(w);
        for (int a = 0; a < na; ++a) {
            const cd got(w[(a * 3 + static_cast<int>(h)) * 2], -w[(a * 3 + static_cast<int>(h)) * 2 + 1]);
            EXPECT_LT(std::abs(got - opt.u[static_cast<size_t>(a)]), 0.01 * std::abs(opt.u[static_cast<size_t>(a)]))
                << "harmonic " << h << " actuator " << a;
        }
    }
}

TEST(Simo, EqualWeightsOneActuatorReachesOptimum) { check_simo_optimum(1, AVC_WEIGHTS_EQUAL, 1); }
TEST(Simo, PathWeightsOneActuatorReachesOptimum) { check_simo_optimum(1, AVC_WEIGHTS_PATH, 2); }
TEST(Simo, GivenWeightsOneActuatorReachesOptimum) { check_simo_optimum(1, AVC_WEIGHTS_GIVEN, 3); }
TEST(Mimo, EqualWeightsTwoActuatorsReachOptimum) { check_simo_optimum(2, AVC_WEIGHTS_EQUAL, 4); }
TEST(Mimo, PathWeightsTwoActuatorsReachOptimum) { check_simo_optimum(2, AVC_WEIGHTS_PATH, 5); }
// Block adaptation (one summed update per 8 samples, spread over the harmonics) reaches
// the same optima.
TEST(Block, SimoGivenWeightsReachOptimum) { check_simo_optimum(1, AVC_WEIGHTS_GIVEN, 3, 8); }
TEST(Block, MimoPathWeightsReachOptimum) { check_simo_optimum(2, AVC_WEIGHTS_PATH, 5, 8); }
TEST(Block, MimoEqualWeightsReachOptimumWithTheLongestBlock) {
    check_simo_optimum(2, AVC_WEIGHTS_EQUAL, 4, AVC_MAX_UPDATE_BLOCK);
}

struct SisoCase {
    std::unique_ptr<avc::Controller> c;
    FirPlant plant{1, 1, 4, kFs};
    std::vector<Tone> tones;
    cd h;
};

SisoCase siso_case(double phase_error_deg, float tau, double gain_error = 1.0, int update_block = 1) {
    SisoCase k;
    k.plant.tap(0, 0, 0) = 0.4;
    k.plant.tap(0, 0, 2) = -0.25;
    k.plant.tap(0, 0, 3) = 0.1;
    const double f = 2500.0;
    k.tones = {Tone{f, {cd(0.08, -0.05)}}};
    k.h = k.plant.response(0, 0, f);
    const PathTable table = path_table(k.plant, grid_with(500.0, 5000.0, 100.0, {f}), phase_error_deg, gain_error);
    avc_config_t cfg = base_config(1, 1);
    cfg.fixed_hz[0] = static_cast<float>(f);
    cfg.tau_s = tau;
    cfg.update_block = update_block;
    k.c = make_controller();
    const avc_table_t view = table.view();
    EXPECT_EQ(k.c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    k.c->enable();
    return k;
}

TEST(Siso, CancelsTheToneCompletely) {
    SisoCase k = siso_case(0.0, 0.05f);
    const long n = static_cast<long>(kFs);
    LoopRun r = run_loop(*k.c, k.plant, k.tones, n);
    const cd e = demodulate(channel(r.e, 1, 0), n - 2000, 2000, 2500.0, kFs);
    // Single sensor, single actuator: the optimum is zero error.
    EXPECT_LT(db(std::norm(e) / std::norm(k.tones[0].phasor[0])), -60.0);
    float w[2];
    k.c->coefficients(w);
    const cd expected = -k.tones[0].phasor[0] / k.h;  // U* = -d / H
    EXPECT_NEAR(w[0], expected.real(), 1e-3 * std::abs(expected));
    EXPECT_NEAR(-w[1], expected.imag(), 1e-3 * std::abs(expected));  // W = Uc - j Us
}

// docs/CONTROL.md section 5: the error phasor decays as exp(-t / tau).
void check_tau(int update_block) {
    for (float tau : {0.02f, 0.1f}) {
        SisoCase k = siso_case(0.0, tau, 1.0, update_block);
        const cd target = -k.tones[0].phasor[0] / k.h;
        const long arming = static_cast<long>(std::ceil(0.02 * kFs - 1e-3));
        const long n = arming + static_cast<long>(3.0 * tau * kFs);
        long crossed = -1;
        for (long k0 = 0; k0 < n && crossed < 0; ++k0) {
            float e[1], u[1];
            k.plant.output(k0, k.tones, e);
            k.c->step(e, u, nullptr);
            k.plant.push(u);
            float w[2];
            k.c->coefficients(w);
            const cd got(w[0], -w[1]);
            if (k0 > arming && std::abs(got - target) < std::exp(-1.0) * std::abs(target)) crossed = k0 - arming;
        }
        ASSERT_GT(crossed, 0);
        const double t = static_cast<double>(crossed) / kFs;
        EXPECT_NEAR(t / tau, 1.0, 0.2) << "tau " << tau << " block " << update_block;
    }
}

TEST(Siso, TauGivesThePredictedConvergenceTime) { check_tau(1); }
// A block of at most tau_s / 20 keeps the time constant (the shorter tau allows 20).
TEST(Block, TauGivesThePredictedConvergenceTime) { check_tau(20); }

TEST(Siso, EightyDegreesPhaseErrorStillConverges) {
    SisoCase k = siso_case(80.0, 0.05f);
    const long n = static_cast<long>(4.0 * kFs);
    LoopRun r = run_loop(*k.c, k.plant, k.tones, n);
    const cd e = demodulate(channel(r.e, 1, 0), n - 2000, 2000, 2500.0, kFs);
    EXPECT_LT(db(std::norm(e) / std::norm(k.tones[0].phasor[0])), -40.0);
    avc_status_t st;
    k.c->status(&st);
    EXPECT_EQ(st.faults, 0u);
}

TEST(Siso, HundredDegreesDivergesAndTheGuardFadesOut) {
    SisoCase k = siso_case(100.0, 0.05f);
    avc_config_t cfg = k.c->config();
    cfg.guard_time_s = 0.2f;
    const PathTable table = path_table(k.plant, grid_with(500.0, 5000.0, 100.0, {2500.0}), 100.0);
    const avc_table_t view = table.view();
    ASSERT_EQ(k.c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    k.c->enable();
    const long n = static_cast<long>(6.0 * kFs);
    LoopRun r = run_loop(*k.c, k.plant, k.tones, n);
    avc_status_t st;
    k.c->status(&st);
    EXPECT_TRUE(st.faults & AVC_FAULT_DIVERGENCE);
    EXPECT_EQ(st.state, AVC_STATE_FAULTED);
    // Find the fade: from the last sample with the full output to the first zero one,
    // the drive ramps down within fade_time_s and then stays at zero.
    const std::vector<float> u = channel(r.u, 1, 0);
    long last_nonzero = -1;
    for (long i = 0; i < n; ++i) {
        if (u[static_cast<size_t>(i)] != 0.0f) last_nonzero = i;
    }
    ASSERT_GT(last_nonzero, 0);
    // Before the guard fired the error had grown by more than the 6 dB margin.
    const long before_fault = last_nonzero - static_cast<long>(0.05 * kFs) - 2000;
    ASSERT_GT(before_fault, 0);
    const cd e = demodulate(channel(r.e, 1, 0), before_fault, 2000, 2500.0, kFs);
    EXPECT_GT(db(std::norm(e) / std::norm(k.tones[0].phasor[0])), 6.0);
    // Envelope over the fade shrinks to zero within fade_time_s (50 ms).
    double peak_early = 0.0, peak_late = 0.0;
    const long fade = static_cast<long>(0.05 * kFs);
    for (long i = last_nonzero - fade; i < last_nonzero - fade + 40; ++i) {
        peak_early = std::max(peak_early, std::fabs(static_cast<double>(u[static_cast<size_t>(i)])));
    }
    for (long i = last_nonzero - 40; i <= last_nonzero; ++i) {
        peak_late = std::max(peak_late, std::fabs(static_cast<double>(u[static_cast<size_t>(i)])));
    }
    EXPECT_LT(peak_late, 0.05 * peak_early);
    float w[2];
    k.c->coefficients(w);
    EXPECT_EQ(w[0], 0.0f);
    EXPECT_EQ(w[1], 0.0f);
}

// Mixed error with a signed linear sum drives e_mix to zero.
TEST(Mixed, DrivesTheMixedErrorToZero) {
    const int ns = 4;
    FirPlant plant(ns, 1, 5, kFs);
    plant.randomise(21);
    const double f = 2500.0;
    std::vector<Tone> tones = {Tone{f, random_phasors(ns, 22)}};
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, {f}));
    avc_config_t cfg = base_config(ns, 1);
    cfg.algorithm = AVC_ALGO_MIXED;
    cfg.fixed_hz[0] = static_cast<float>(f);
    cfg.mix_group_count = 1;
    cfg.mix_group_mask[0] = 0b0111;  // sensors 0, 1, 2; sensor 3 is not controlled
    cfg.mix_reference[0] = 0;
    cfg.weight_mode = AVC_WEIGHTS_PATH;
    auto c = make_controller();
    const avc_table_t view = table.view();
    ASSERT_EQ(c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    const long n = static_cast<long>(2.0 * kFs);
    LoopRun r = run_loop(*c, plant, tones, n);
    // Independent mix: sigma from the true phases against the reference, b = A_s / sum A_k^2 (path weights).
    const auto H = paths_at(plant, f);
    double sum_a2 = 0.0;
    for (int s = 0; s < 3; ++s) sum_a2 += std::norm(H[static_cast<size_t>(s)][0]);
    cd e_mix = 0.0, d_mix = 0.0;
    const auto e = residuals(r, ns, n, 2000, f);
    for (int s = 0; s < 3; ++s) {
        const cd hs = H[static_cast<size_t>(s)][0];
        const double sigma = std::real(hs * std::conj(H[0][0])) < 0.0 ? -1.0 : 1.0;
        const double b = std::abs(hs) / sum_a2;
        e_mix += sigma * b * e[static_cast<size_t>(s)];
        d_mix += sigma * b * tones[0].phasor[static_cast<size_t>(s)];
    }
    EXPECT_LT(db(std::norm(e_mix) / std::norm(d_mix)), -50.0);
}

// Two sensors in near anti-phase (H2 = -0.9 H1) and a 20 % magnitude error on H2:
// with all-positive weights the estimated mixed path has the wrong sign (phase error
// 180 degrees) and the loop diverges; the automatic sign rule keeps it at 4 degrees or so.
struct AntiPhase {
    FirPlant plant{2, 1, 3, kFs};
    std::vector<Tone> tones;
    PathTable table;
    avc_config_t cfg{};
};

AntiPhase anti_phase() {
    AntiPhase k;
    k.plant.tap(0, 0, 0) = 0.5;
    k.plant.tap(0, 0, 1) = 0.2;
    k.plant.tap(1, 0, 0) = -0.45;
    k.plant.tap(1, 0, 1) = -0.18;
    const double f = 2500.0;
    k.tones = {Tone{f, {cd(0.05, 0.01), cd(-0.02, 0.04)}}};
    // The estimate of sensor 1's path is 1.22 times too large.
    PathTable t;
    for (double hz : grid_with(500.0, 5000.0, 100.0, {f})) {
        t.freqs.push_back(static_cast<float>(hz));
        for (int s = 0; s < 2; ++s) {
            const cd h = k.plant.response(s, 0, hz) * (s == 1 ? 1.22 : 1.0);
            t.re.push_back(static_cast<float>(h.real()));
            t.im.push_back(static_cast<float>(h.imag()));
        }
    }
    k.table = t;
    k.cfg = base_config(2, 1);
    k.cfg.algorithm = AVC_ALGO_MIXED;
    k.cfg.fixed_hz[0] = static_cast<float>(f);
    k.cfg.tau_s = 0.05f;
    k.cfg.guard_time_s = 0.2f;
    // The test plant does not clip; keep the rails out of the way so the guard decides.
    k.cfg.sensor_rail_low_v = -100.0f;
    k.cfg.sensor_rail_high_v = 100.0f;
    return k;
}

TEST(Mixed, SignRuleKeepsItStableWhereAllPositiveDiverges) {
    for (int mode : {AVC_MIX_SIGNS_GIVEN, AVC_MIX_SIGNS_AUTO}) {
        AntiPhase k = anti_phase();
        k.cfg.mix_sign_mode = mode;  // given signs: the default +1, +1
        auto c = make_controller();
        const avc_table_t view = k.table.view();
        ASSERT_EQ(c->configure(k.cfg, &view, nullptr, nullptr), AVC_OK);
        c->enable();
        const long n = static_cast<long>(3.0 * kFs);
        LoopRun r = run_loop(*c, k.plant, k.tones, n);
        avc_status_t st;
        c->status(&st);
        if (mode == AVC_MIX_SIGNS_GIVEN) {
            EXPECT_TRUE(st.faults & AVC_FAULT_DIVERGENCE) << "all-positive mixing should diverge";
        } else {
            EXPECT_EQ(st.faults, 0u);
            const auto e = residuals(r, 2, n, 2000, 2500.0);
            const cd e_mix = e[0] - e[1];
            const cd d_mix = k.tones[0].phasor[0] - k.tones[0].phasor[1];
            EXPECT_LT(db(std::norm(e_mix) / std::norm(d_mix)), -40.0);
        }
    }
}

// Switched error: with 1 ms switching the sum of the sets follows the average gradient,
// i.e. the equal-weight optimum; with 0.1 s it settles to a compromise that still
// reduces the summed level. Both converge (bounded, steady coefficients).
void check_switched(float period_s, double tolerance_db, int update_block = 1) {
    const int ns = 4;
    FirPlant plant(ns, 1, 5, kFs);
    plant.randomise(31);
    const double f = 2500.0;
    std::vector<Tone> tones = {Tone{f, random_phasors(ns, 32)}};
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, {f}));
    avc_config_t cfg = base_config(ns, 1);
    cfg.algorithm = AVC_ALGO_SWITCHED;
    cfg.fixed_hz[0] = static_cast<float>(f);
    cfg.switch_period_s = period_s;
    cfg.tau_s = 0.5f;
    cfg.update_block = update_block;
    auto c = make_controller();
    const avc_table_t view = table.view();
    ASSERT_EQ(c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    c->enable();
    const long n = static_cast<long>(12.0 * kFs);
    const long tail = static_cast<long>(0.8 * kFs);  // two full rounds at 0.1 s
    LoopRun r = run_loop(*c, plant, tones, n);
    const auto H = paths_at(plant, f);
    const std::vector<double> b(ns, 1.0);
    const Optimum opt = weighted_optimum(H, tones[0].phasor, b);
    const double before = weighted(tones[0].phasor, b);
    const double after = weighted(residuals(r, ns, n, tail, f), b);
    EXPECT_LT(db(after / before), -1.0);
    EXPECT_NEAR(db(after / opt.cost), 0.0, tolerance_db) << "period " << period_s;
    // Converged: one more stretch changes the summed level by little.
    LoopRun more = run_loop(*c, plant, tones, tail, n);
    const double later = weighted(residuals(more, ns, tail, tail, f), b);
    EXPECT_NEAR(db(later / after), 0.0, 0.2);
}

TEST(Switched, OneMillisecondConverges) { check_switched(0.001f, 0.2); }
TEST(Switched, PointOneSecondConverges) { check_switched(0.1f, 3.0); }
// 1 ms is 20 samples: blocks of 8 end at every switch, where the sensor's pending samples
// update its own set.
TEST(Block, SwitchedOneMillisecondConverges) { check_switched(0.001f, 0.2, 8); }

// Projected error with the exact transmissibility behaves as SISO on the virtual sensor.
TEST(Projected, ExactTransmissibilityMatchesControllingTheVirtualSensor) {
    const int ns = 2;  // sensor 0 measured, sensor 1 virtual
    FirPlant plant(ns, 1, 5, kFs);
    plant.randomise(41);
    const double f = 2500.0;
    const cd d_p(0.06, -0.03);
    const cd T(-0.7, 1.1);  // primary vibration at v is T times that at p
    std::vector<Tone> tones = {Tone{f, {d_p, T * d_p}}};
    const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, {f}));
    PathTable ratio;
    for (double hz : grid_with(500.0, 5000.0, 100.0, {f})) {
        ratio.freqs.push_back(static_cast<float>(hz));
        ratio.re.push_back(static_cast<float>(T.real()));
        ratio.im.push_back(static_cast<float>(T.imag()));
    }
    const avc_table_t view = table.view();
    const avc_table_t ratio_view = ratio.view();
    const long n = static_cast<long>(1.5 * kFs);

    avc_config_t cfg = base_config(ns, 1);
    cfg.fixed_hz[0] = static_cast<float>(f);
    cfg.tau_s = 0.05f;
    cfg.algorithm = AVC_ALGO_PROJECTED;
    cfg.projected_measured = 0;
    cfg.projected_virtual = 1;
    auto projected = make_controller();
    ASSERT_EQ(projected->configure(cfg, &view, &ratio_view, nullptr), AVC_OK);
    projected->enable();
    // The virtual sensor's input is ignored: feed it garbage to prove it.
    LoopRun r;
    r.e.resize(static_cast<size_t>(n * ns));
    for (long k = 0; k < n; ++k) {
        float e[2], u[1];
        plant.output(k, tones, e);
        r.e[static_cast<size_t>(2 * k)] = e[0];
        r.e[static_cast<size_t>(2 * k + 1)] = e[1];
        e[1] = 0.3f * static_cast<float>(std::sin(0.37 * static_cast<double>(k)));
        projected->step(e, u, nullptr);
        plant.push(u);
    }
    const cd e_v = demodulate(channel(r.e, ns, 1), n - 2000, 2000, f, kFs);
    EXPECT_LT(db(std::norm(e_v) / std::norm(T * d_p)), -40.0);

    FirPlant plant2(ns, 1, 5, kFs);
    plant2.randomise(41);
    cfg.algorithm = AVC_ALGO_SISO;
    cfg.siso_sensor = 1;
    auto siso = make_controller();
    ASSERT_EQ(siso->configure(cfg, &view, nullptr, nullptr), AVC_OK);
    siso->enable();
    run_loop(*siso, plant2, tones, n);
    float wp[2], ws[2];
    projected->coefficients(wp);
    siso->coefficients(ws);
    const double scale = std::hypot(ws[0], ws[1]);
    EXPECT_NEAR(wp[0], ws[0], 0.01 * scale);
    EXPECT_NEAR(wp[1], ws[1], 0.01 * scale);
}

// Harmonics run as parallel loops: controlling three at once gives each the result it
// gets alone.
TEST(Harmonics, ParallelLoopsDoNotInteract) {
    const int ns = 3;
    const std::vector<double> f = {1000.0, 2000.0, 3000.0};
    std::vector<Tone> tones;
    for (size_t n = 0; n < f.size(); ++n) tones.push_back(Tone{f[n], random_phasors(ns, 50 + static_cast<unsigned>(n))});
    auto run = [&](const std::vector<size_t>& which, std::vector<std::vector<cd>>& out) {
        FirPlant plant(ns, 1, 6, kFs);
        plant.randomise(51);
        const PathTable table = path_table(plant, grid_with(500.0, 5000.0, 50.0, f));
        avc_config_t cfg = base_config(ns, 1);
        cfg.algorithm = AVC_ALGO_SIMO;
        cfg.n_harmonics = static_cast<int32_t>(which.size());
        for (size_t i = 0; i < which.size(); ++i) cfg.fixed_hz[i] = static_cast<float>(f[which[i]]);
        cfg.tau_s = 0.05f;
        auto c = make_controller();
        const avc_table_t view = table.view();
        ASSERT_EQ(c->configure(cfg, &view, nullptr, nullptr), AVC_OK);
        c->enable();
        std::vector<Tone> present;
        for (size_t i : which) present.push_back(tones[i]);
        const long n = static_cast<long>(1.0 * kFs);
        LoopRun r = run_loop(*c, plant, present, n);
        out.clear();
        for (size_t i : which) out.push_back(residuals(r, ns, n, 2000, f[i]));
    };
    std::vector<std::vector<cd>> together;
    run({0, 1, 2}, together);
    for (size_t i = 0; i < 3; ++i) {
        std::vector<std::vector<cd>> alone;
        run({i}, alone);
        const std::vector<double> b(ns, 1.0);
        EXPECT_NEAR(db(weighted(together[i], b) / weighted(alone[0], b)), 0.0, 0.05) << i;
    }
}

}  // namespace
