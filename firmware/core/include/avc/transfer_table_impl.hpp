// Template members of TransferTable (included by transfer_table.hpp only).
#pragma once

#include <math.h>

#include "avc/oscillator.hpp"

namespace avc {

template <int Rows, int Cols>
void TransferTable<Rows, Cols>::load(const avc_table_t& table, int rows, int cols) {
    n_points_ = table.n_points;
    for (int32_t i = 0; i < n_points_; ++i) freqs_hz_[i] = table.freqs_hz[i];
    for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < cols; ++c) {
            double previous_phase = 0.0;
            for (int32_t i = 0; i < n_points_; ++i) {
                const int32_t k = (i * rows + r) * cols + c;
                const double re = table.re[k];
                const double im = table.im[k];
                magnitude_[r][c][i] = static_cast<float>(sqrt(re * re + im * im));
                double phase = atan2(im, re);
                if (i > 0) {
                    // Unwrap: take the branch nearest to the previous point.
                    double step = phase - previous_phase;
                    step -= 2.0 * kPi * floor((step + kPi) / (2.0 * kPi));
                    phase = previous_phase + step;
                }
                phase_[r][c][i] = static_cast<float>(phase);
                previous_phase = phase;
            }
        }
    }
}

template <int Rows, int Cols>
float TransferTable<Rows, Cols>::row_norm(int32_t i, int row, int cols) const {
    float sum = 0.0f;
    for (int c = 0; c < cols; ++c) sum += magnitude_[row][c][i] * magnitude_[row][c][i];
    return sqrtf(sum);
}

template <int Rows, int Cols>
GridPosition TransferTable<Rows, Cols>::locate(float f_hz) const {
    GridPosition at{0, 0.0f, false};
    if (n_points_ < 2 || !(f_hz >= freqs_hz_[0]) || !(f_hz <= freqs_hz_[n_points_ - 1])) {
        return at;
    }
    int32_t lo = 0;
    int32_t hi = n_points_ - 1;
    while (hi - lo > 1) {
        const int32_t mid = (lo + hi) / 2;
        if (freqs_hz_[mid] <= f_hz) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    at.index = lo;
    at.t = (f_hz - freqs_hz_[lo]) / (freqs_hz_[hi] - freqs_hz_[lo]);
    at.inside = true;
    return at;
}

template <int Rows, int Cols>
void TransferTable<Rows, Cols>::magnitude_phase(const GridPosition& at, int row, int col,
                                                float& magnitude, float& phase) const {
    const int32_t i = at.index;
    const float* m = magnitude_[row][col];
    const float* p = phase_[row][col];
    magnitude = m[i] + at.t * (m[i + 1] - m[i]);
    phase = p[i] + at.t * (p[i + 1] - p[i]);
}

template <int Rows, int Cols>
Complex TransferTable<Rows, Cols>::value(const GridPosition& at, int row, int col) const {
    float magnitude = 0.0f;
    float phase = 0.0f;
    magnitude_phase(at, row, col, magnitude, phase);
    float c = 0.0f;
    float s = 0.0f;
    cos_sin(phase_from_radians(phase), c, s);
    return Complex{magnitude * c, magnitude * s};
}

}  // namespace avc
