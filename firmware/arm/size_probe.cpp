// Minimal image for the ARM size report: one controller in static storage,
// configured with a two-point table and stepped. Not a board program.
#include "avc/controller.hpp"

namespace {
avc::Controller controller;
float freqs[2] = {500.0f, 5000.0f};
float re[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {};
float im[2 * AVC_MAX_SENSORS * AVC_MAX_ACTUATORS] = {};
volatile float sink;
}  // namespace

int main() {
    controller.init();
    avc_config_t cfg = avc::default_config();
    cfg.n_sensors = 7;
    cfg.algorithm = AVC_ALGO_SIMO;
    for (float& v : re) v = 1.0f;
    const avc_table_t table{2, freqs, re, im};
    controller.configure(cfg, &table, nullptr, nullptr);
    controller.enable();
    float e[AVC_MAX_SENSORS] = {};
    float u[AVC_MAX_ACTUATORS] = {};
    uint16_t dac[AVC_MAX_ACTUATORS] = {};
    for (int k = 0; k < 1000; ++k) {
        controller.step(e, u, dac);
        sink = u[0];
    }
    return 0;
}
