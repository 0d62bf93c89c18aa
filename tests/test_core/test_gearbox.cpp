// Harmonics that follow a named mesh of the engaged gear: frequencies from the gearbox
// description (hand-computed from tooth counts), gears outside it refused or treated as
// not known, and the output continuous when the operating point moves.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "avc/controller.hpp"

namespace {

// The demonstration gearbox's tooth counts (7 gears, final drive 17:71).
avc_gearbox_t demo_gearbox() {
    avc_gearbox_t g{};
    const float pinion[7] = {12, 17, 23, 29, 34, 39, 43};
    const float wheel[7] = {43, 40, 37, 33, 30, 27, 25};
    g.n_gears = 7;
    for (int i = 0; i < 7; ++i) {
        g.pinion_teeth[i] = pinion[i];
        g.wheel_teeth[i] = wheel[i];
    }
    g.final_pinion_teeth = 17;
    g.final_wheel_teeth = 71;
    return g;
}

struct Fixture {
    std::unique_ptr<avc::Controller> c = std::make_unique<avc::Controller>();
    float f[2] = {100.0f, 9000.0f};
    float re[2] = {0.1f, 0.1f};
    float im[2] = {0.0f, 0.0f};
    avc_config_t cfg = avc::default_config();
    Fixture() {
        c->init();
        cfg.reference_mode = AVC_REF_RPM;
        cfg.n_harmonics = 3;
        cfg.orders[0] = 1.0f;
        cfg.orders[1] = 2.0f;
        cfg.orders[2] = 1.0f;
        cfg.mesh[0] = AVC_MESH_GEAR;
        cfg.mesh[1] = AVC_MESH_GEAR;
        cfg.mesh[2] = AVC_MESH_FINAL;
        cfg.gearbox = demo_gearbox();
    }
    int32_t configure(avc_error_t* err = nullptr) {
        const avc_table_t t{2, f, re, im};
        return c->configure(cfg, &t, nullptr, err);
    }
    avc_status_t status() const {
        avc_status_t st;
        c->status(&st);
        return st;
    }
};

TEST(Gearbox, FrequenciesFollowTheEngagedGearsMeshes) {
    Fixture x;
    ASSERT_EQ(x.configure(), AVC_OK);
    x.c->set_operating_point(3000.0f, 3);
    avc_status_t st = x.status();
    // 3rd gear: 23 teeth on the input shaft; final drive 17 teeth at 23/37 of the input speed.
    EXPECT_NEAR(st.frequencies_hz[0], 3000.0 / 60.0 * 23.0, 1e-3);
    EXPECT_NEAR(st.frequencies_hz[1], 3000.0 / 60.0 * 46.0, 1e-3);
    EXPECT_NEAR(st.frequencies_hz[2], 3000.0 / 60.0 * 23.0 / 37.0 * 17.0, 1e-3);
    EXPECT_EQ(st.active_harmonics, 7u);
    EXPECT_EQ(st.gear, 3);
    x.c->set_operating_point(3000.0f, 4);  // 29 teeth, 29/33
    st = x.status();
    EXPECT_NEAR(st.frequencies_hz[0], 1450.0, 1e-3);
    EXPECT_NEAR(st.frequencies_hz[2], 3000.0 / 60.0 * 29.0 / 33.0 * 17.0, 1e-3);
    // The speed alone keeps the gear.
    x.c->set_rpm(1500.0f);
    EXPECT_NEAR(x.status().frequencies_hz[0], 725.0, 1e-3);
    // Not known (0) and beyond the gearbox: the gear's meshes are off, nothing aliases.
    for (int32_t gear : {0, 8, -1}) {
        x.c->set_operating_point(3000.0f, gear);
        st = x.status();
        EXPECT_EQ(st.gear, 0);
        EXPECT_EQ(st.active_harmonics, 0u) << gear;
    }
}

TEST(Gearbox, AMeshHarmonicNeedsAGearbox) {
    Fixture x;
    x.cfg.gearbox = avc_gearbox_t{};
    avc_error_t err = avc::make_error(AVC_OK, nullptr);
    EXPECT_EQ(x.configure(&err), AVC_ERR_RANGE);
    EXPECT_STREQ(err.field, "gearbox.n_gears");
    x.cfg.gearbox = demo_gearbox();
    x.cfg.gearbox.wheel_teeth[2] = 0.0f;
    EXPECT_EQ(x.configure(&err), AVC_ERR_RANGE);
    EXPECT_STREQ(err.field, "gearbox.wheel_teeth");
    EXPECT_EQ(err.index, 2);
    x.cfg.gearbox = demo_gearbox();
    x.cfg.initial_gear = 9;
    EXPECT_EQ(x.configure(&err), AVC_ERR_RANGE);
    EXPECT_STREQ(err.field, "initial_gear");
    EXPECT_EQ(err.hi, 7.0f);
    x.cfg.initial_gear = 3;
    x.cfg.mesh[1] = 7;
    EXPECT_EQ(x.configure(&err), AVC_ERR_UNKNOWN_MODE);
    EXPECT_STREQ(err.field, "mesh");
    EXPECT_EQ(err.index, 1);
    EXPECT_FALSE(x.c->configured());
}

TEST(Gearbox, TheOutputStaysContinuousWhenTheGearAndSpeedChange) {
    // A plant with a 0.1 V/V path: adapt on a tone, then move the operating point every
    // 200 samples; the output may change per sample no more than a sinusoid of its
    // amplitude at the highest frequency can (2 pi f / fs x amplitude), plus the slow
    // coefficient change.
    Fixture x;
    x.cfg.n_harmonics = 1;
    x.cfg.mesh[0] = AVC_MESH_GEAR;
    x.cfg.initial_rpm = 3000.0f;
    x.cfg.initial_gear = 3;
    x.cfg.tau_s = 0.05f;
    x.cfg.guard_time_s = 10.0f;
    ASSERT_EQ(x.configure(), AVC_OK);
    x.c->enable();
    const double fs = 20000.0;
    double phase = 0.0;
    float u_prev = 0.0f;
    double worst_jump = 0.0;
    double amplitude = 0.0;
    for (int k = 0; k < 60000; ++k) {
        const avc_status_t st = x.status();
        const double f = st.frequencies_hz[0];
        phase += 2.0 * M_PI * f / fs;
        // The disturbance at the mesh frequency plus the actuator through 0.1 V/V.
        float e = static_cast<float>(0.3 * std::cos(phase)) + 0.1f * u_prev;
        float u = 0.0f;
        x.c->step(&e, &u, nullptr);
        if (k > 20000) {
            amplitude = std::max(amplitude, static_cast<double>(std::fabs(u)));
            worst_jump = std::max(worst_jump, static_cast<double>(std::fabs(u - u_prev)));
        }
        u_prev = u;
        if (k > 20000 && k % 200 == 0) x.c->set_operating_point(3000.0f + static_cast<float>((k / 200) % 7), 3 + (k / 2000) % 2);
    }
    ASSERT_GT(amplitude, 1.0);  // it did adapt to a real drive
    const double f_max = 3007.0 / 60.0 * 29.0;
    EXPECT_LT(worst_jump, 1.05 * 2.0 * M_PI * f_max / fs * amplitude);
}

}  // namespace
