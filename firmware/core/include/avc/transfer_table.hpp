// Complex transfer functions tabulated over frequency, interpolated at a harmonic.
//
// Stored as magnitude and unwrapped phase, and interpolated linearly in both: across a
// lightly damped resonance or a pure delay this keeps the magnitude, where re/im
// interpolation would shrink it between points. Interpolation is called only when a
// frequency changes, never per sample.
#pragma once

#include <stdint.h>

#include "avc/config.h"

namespace avc {

struct Complex {
    float re;
    float im;
};

// Position of f on the grid: points i and i + 1, weight t of point i + 1.
struct GridPosition {
    int32_t index;
    float t;
    bool inside;
};

template <int Rows, int Cols>
class TransferTable {
public:
    static constexpr int kRows = Rows;
    static constexpr int kCols = Cols;

    // Validation is the caller's job (see validate_table); this only copies.
    void load(const avc_table_t& table, int rows, int cols);

    GridPosition locate(float f_hz) const;
    // Magnitude and unwrapped phase (radians) of element (row, col) at a located position.
    void magnitude_phase(const GridPosition& at, int row, int col, float& magnitude,
                         float& phase) const;
    Complex value(const GridPosition& at, int row, int col) const;

    int32_t points() const { return n_points_; }
    float frequency_hz(int32_t i) const { return freqs_hz_[i]; }
    // sqrt(sum_c |H_rc|^2) over the first cols columns of row r at grid point i.
    float row_norm(int32_t i, int row, int cols) const;
    // |H_rc| at grid point i.
    float magnitude_at(int32_t i, int row, int col) const { return magnitude_[row][col][i]; }
    // Unwrapped phase (radians) of H_rc at grid point i.
    float phase_at(int32_t i, int row, int col) const { return phase_[row][col][i]; }
    float first_hz() const { return n_points_ > 0 ? freqs_hz_[0] : 0.0f; }
    float last_hz() const { return n_points_ > 0 ? freqs_hz_[n_points_ - 1] : 0.0f; }

private:
    int32_t n_points_ = 0;
    float freqs_hz_[AVC_MAX_TABLE_POINTS] = {};
    float magnitude_[Rows][Cols][AVC_MAX_TABLE_POINTS] = {};
    float phase_[Rows][Cols][AVC_MAX_TABLE_POINTS] = {};
};

}  // namespace avc

#include "avc/transfer_table_impl.hpp"
