// Narrowband test plants written independently of the controller: per (sensor,
// actuator) an FIR path behind a one-sample loop latency, tonal disturbances, and the
// analytic quantities the tests compare against (frequency responses, phasors,
// weighted least-squares optima).
#pragma once

#include <algorithm>
#include <cmath>
#include <complex>
#include <memory>
#include <random>
#include <vector>

#include "avc/controller.hpp"

namespace avc_test {

using cd = std::complex<double>;
constexpr double kTwoPi = 6.283185307179586476925;
constexpr double kFs = 20000.0;

// Controllers are large (tables in the instance): keep them off the stack.
inline std::unique_ptr<avc::Controller> make_controller() {
    auto c = std::make_unique<avc::Controller>();
    c->init();
    return c;
}

struct Tone {
    double f_hz;
    std::vector<cd> phasor;  // per sensor: d_s(t) = Re(D e^{j 2 pi f k / fs})
};

class FirPlant {
public:
    FirPlant(int ns, int na, int taps, double fs) : ns_(ns), na_(na), taps_(taps), fs_(fs) {
        h_.assign(static_cast<size_t>(ns * na * taps), 0.0);
        history_.assign(static_cast<size_t>(na * taps), 0.0);
    }
    double& tap(int s, int a, int m) { return h_[static_cast<size_t>((s * na_ + a) * taps_ + m)]; }
    double tap(int s, int a, int m) const {
        return h_[static_cast<size_t>((s * na_ + a) * taps_ + m)];
    }

    void randomise(unsigned seed) {
        std::mt19937 rng(seed);
        std::normal_distribution<double> g(0.0, 1.0);
        for (double& v : h_) v = 0.3 * g(rng);
    }

    // Response phasor from an actuator phasor W (u = Re(W e^{j w k})) to sensor s:
    // u[k - 1 - m] contributes h_m e^{-j w (1 + m)}.
    cd response(int s, int a, double f_hz) const {
        const double w = kTwoPi * f_hz / fs_;
        cd sum = 0.0;
        for (int m = 0; m < taps_; ++m) sum += tap(s, a, m) * std::exp(cd(0.0, -w * (1 + m)));
        return sum;
    }

    // Sensor samples at time k from the actuator outputs before k.
    void output(long k, const std::vector<Tone>& tones, float* e) const {
        for (int s = 0; s < ns_; ++s) {
            double v = 0.0;
            for (const Tone& t : tones) {
                v += std::real(t.phasor[static_cast<size_t>(s)] *
                               std::exp(cd(0.0, kTwoPi * t.f_hz * static_cast<double>(k) / fs_)));
            }
            for (int a = 0; a < na_; ++a) {
                for (int m = 0; m < taps_; ++m) v += tap(s, a, m) * history_[static_cast<size_t>(a * taps_ + m)];
            }
            e[s] = static_cast<float>(v);
        }
    }
    // Push this sample's actuator outputs (they act from the next sample on).
    void push(const float* u) {
        for (int a = 0; a < na_; ++a) {
            for (int m = taps_ - 1; m > 0; --m) {
                history_[static_cast<size_t>(a * taps_ + m)] = history_[static_cast<size_t>(a * taps_ + m - 1)];
            }
            history_[static_cast<size_t>(a * taps_)] = u[a];
        }
    }

    int sensors() const { return ns_; }
    int actuators() const { return na_; }
    double fs() const { return fs_; }

private:
    int ns_, na_, taps_;
    double fs_;
    std::vector<double> h_;
    std::vector<double> history_;
};

// The plant's frequency response on a grid, as the controller's table (optionally with a
// phase error in degrees and a gain factor applied to every path).
struct PathTable {
    std::vector<float> freqs, re, im;
    avc_table_t view() const {
        return avc_table_t{static_cast<int32_t>(freqs.size()), freqs.data(), re.data(), im.data()};
    }
};

inline PathTable path_table(const FirPlant& p, const std::vector<double>& grid,
                            double phase_error_deg = 0.0, double gain = 1.0) {
    PathTable t;
    const cd rot = gain * std::exp(cd(0.0, phase_error_deg * kTwoPi / 360.0));
    for (double f : grid) {
        t.freqs.push_back(static_cast<float>(f));
        for (int s = 0; s < p.sensors(); ++s) {
            for (int a = 0; a < p.actuators(); ++a) {
                const cd h = p.response(s, a, f) * rot;
                t.re.push_back(static_cast<float>(h.real()));
                t.im.push_back(static_cast<float>(h.imag()));
            }
        }
    }
    return t;
}

// Grid from lo to hi in steps of df plus the given exact frequencies (sorted, unique).
inline std::vector<double> grid_with(double lo, double hi, double df, std::vector<double> exact) {
    std::vector<double> g;
    for (double f = lo; f <= hi + 1e-9; f += df) g.push_back(f);
    for (double f : exact) g.push_back(f);
    std::sort(g.begin(), g.end());
    std::vector<double> out;
    for (double f : g) {
        if (out.empty() || f - out.back() > 1e-3) out.push_back(f);
    }
    return out;
}

// Phasor of x at f over samples [k0, k0 + n): 2/n sum x e^{-j w k}, n whole periods.
inline cd demodulate(const std::vector<float>& x, long k0, long n, double f_hz, double fs) {
    cd sum = 0.0;
    for (long k = k0; k < k0 + n; ++k) {
        sum += static_cast<double>(x[static_cast<size_t>(k)]) *
               std::exp(cd(0.0, -kTwoPi * f_hz * static_cast<double>(k) / fs));
    }
    return 2.0 * sum / static_cast<double>(n);
}

// Weighted least squares for up to two actuators: minimise sum_s b_s |d_s + sum_a H_sa U_a|^2.
struct Optimum {
    std::vector<cd> u;
    double cost;
};

inline Optimum weighted_optimum(const std::vector<std::vector<cd>>& H,  // [s][a]
                                const std::vector<cd>& d, const std::vector<double>& b) {
    const size_t ns = d.size();
    const size_t na = H[0].size();
    // Normal equations A U = -r with A = H^H B H, r = H^H B d.
    cd A[2][2] = {{0.0, 0.0}, {0.0, 0.0}};
    cd r[2] = {0.0, 0.0};
    for (size_t s = 0; s < ns; ++s) {
        for (size_t i = 0; i < na; ++i) {
            r[i] += std::conj(H[s][i]) * b[s] * d[s];
            for (size_t j = 0; j < na; ++j) A[i][j] += std::conj(H[s][i]) * b[s] * H[s][j];
        }
    }
    Optimum o;
    if (na == 1) {
        o.u = {-r[0] / A[0][0]};
    } else {
        const cd det = A[0][0] * A[1][1] - A[0][1] * A[1][0];
        o.u = {-(A[1][1] * r[0] - A[0][1] * r[1]) / det, -(A[0][0] * r[1] - A[1][0] * r[0]) / det};
    }
    o.cost = 0.0;
    for (size_t s = 0; s < ns; ++s) {
        cd e = d[s];
        for (size_t a = 0; a < na; ++a) e += H[s][a] * o.u[a];
        o.cost += b[s] * std::norm(e);
    }
    return o;
}

// Closed loop: runs the controller against the plant, recording sensors and outputs.
struct LoopRun {
    std::vector<float> e;  // [k][s]
    std::vector<float> u;  // [k][a]
    std::vector<uint16_t> dac;
};

inline LoopRun run_loop(avc::Controller& c, FirPlant& plant, const std::vector<Tone>& tones, long n,
                    long k0 = 0) {
    LoopRun r;
    const int ns = plant.sensors();
    const int na = plant.actuators();
    r.e.resize(static_cast<size_t>(n * ns));
    r.u.resize(static_cast<size_t>(n * na));
    r.dac.resize(static_cast<size_t>(n * na));
    for (long k = 0; k < n; ++k) {
        float* e = &r.e[static_cast<size_t>(k * ns)];
        float* u = &r.u[static_cast<size_t>(k * na)];
        plant.output(k0 + k, tones, e);
        c.step(e, u, &r.dac[static_cast<size_t>(k * na)]);
        plant.push(u);
    }
    return r;
}

// One sensor's samples from a run.
inline std::vector<float> channel(const std::vector<float>& data, int count, int index) {
    std::vector<float> x;
    for (size_t k = static_cast<size_t>(index); k < data.size(); k += static_cast<size_t>(count)) {
        x.push_back(data[k]);
    }
    return x;
}

inline double db(double power_ratio) { return 10.0 * std::log10(power_ratio); }

}  // namespace avc_test
