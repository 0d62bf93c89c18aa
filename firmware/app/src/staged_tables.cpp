#include "avc/app/staged_tables.hpp"

#include <string.h>

namespace avc {

static_assert(sizeof(avc_msg_table_chunk_t) == 12, "table chunk layout");

void StagedTables::init(PathTable& secondary, ScalarTable& transmissibility) {
    secondary_ = &secondary;
    transmissibility_ = &transmissibility;
    secondary.n_points = 0;
    transmissibility.n_points = 0;
    memset(received_, 0, sizeof(received_));
    in_progress_[0] = in_progress_[1] = 0;
}

void StagedTables::discard(uint8_t table) {
    View v;
    if (!view(table, &v)) return;
    *v.n_points = 0;
    memset(received_[table], 0, sizeof(received_[table]));
    in_progress_[table] = 0;
}

bool StagedTables::view(uint8_t table, View* out) const {
    if (table == AVC_TABLE_SECONDARY) {
        PathTable& t = *secondary_;
        *out = {t.freqs_hz, t.re, t.im, &t.n_points, &t.rows, &t.cols, AVC_MAX_SENSORS, AVC_MAX_ACTUATORS};
        return true;
    }
    if (table == AVC_TABLE_TRANSMISSIBILITY) {
        ScalarTable& t = *transmissibility_;
        *out = {t.freqs_hz, t.re, t.im, &t.n_points, &t.rows, &t.cols, 1, 1};
        return true;
    }
    return false;
}

bool StagedTables::write(const avc_msg_table_chunk_t& c, const uint8_t* data, DeviceError* error) {
    View t;
    if (!view(c.table, &t)) return *error = range_error("table", 0.0f, 1.0f, "0 secondary path, 1 transmissibility"), false;
    if (c.rows < 1 || c.rows > t.max_rows) return *error = range_error("rows", 1.0f, static_cast<float>(t.max_rows)), false;
    if (c.cols < 1 || c.cols > t.max_cols) return *error = range_error("cols", 1.0f, static_cast<float>(t.max_cols)), false;
    if (c.n_points < 2 || c.n_points > AVC_MAX_TABLE_POINTS) {
        return *error = range_error("n_points", 2.0f, static_cast<float>(AVC_MAX_TABLE_POINTS)), false;
    }
    if (c.count < 1 || c.count > AVC_TABLE_CHUNK_POINTS || c.first_point + c.count > c.n_points) {
        return *error = field_error("first_point", "the chunk must lie inside the table, at most 15 points"), false;
    }
    uint32_t* got = received_[c.table];
    if (c.first_point == 0) {
        // A new table: unusable until every point has arrived.
        *t.n_points = 0;
        memset(got, 0, sizeof(received_[0]));
        in_progress_[c.table] = c.n_points;
        *t.rows = c.rows;
        *t.cols = c.cols;
    } else if (in_progress_[c.table] == 0) {
        return *error = field_error("first_point", "no table in progress: send point 0 first"), false;
    } else if (*t.rows != c.rows || *t.cols != c.cols || in_progress_[c.table] != c.n_points) {
        return *error = field_error("rows", "chunk shape differs from the table's first chunk"), false;
    }
    const uint32_t cells = static_cast<uint32_t>(c.rows) * c.cols;
    for (uint32_t k = 0; k < c.count; ++k) {
        const uint32_t point = c.first_point + k;
        const uint8_t* at = data + k * (1u + 2u * cells) * 4u;
        memcpy(&t.freqs[point], at, 4);
        for (uint32_t j = 0; j < cells; ++j) {
            memcpy(&t.re[point * cells + j], at + 4u + 8u * j, 4);
            memcpy(&t.im[point * cells + j], at + 8u + 8u * j, 4);
        }
        got[point / 32u] |= 1u << (point % 32u);
    }
    for (uint32_t p = 0; p < c.n_points; ++p) {
        if (!(got[p / 32u] & (1u << (p % 32u)))) return true;  // still missing points
    }
    *t.n_points = c.n_points;
    in_progress_[c.table] = 0;
    return true;
}

uint32_t StagedTables::read(uint8_t table, uint16_t first, uint16_t count, uint8_t* out, avc_msg_table_chunk_t* head,
                            DeviceError* error) const {
    View t;
    if (!view(table, &t)) return *error = range_error("table", 0.0f, 1.0f, "0 secondary path, 1 transmissibility"), 0;
    const uint16_t n_points = *t.n_points;
    if (n_points == 0) {
        *error = field_error("table", incomplete(table) ? "the table is incomplete: points still missing"
                                                          : "the table is empty");
        return 0;
    }
    if (first >= n_points) return *error = range_error("first_point", 0.0f, static_cast<float>(n_points - 1)), 0;
    if (count > AVC_TABLE_CHUNK_POINTS) count = AVC_TABLE_CHUNK_POINTS;
    if (first + count > n_points) count = static_cast<uint16_t>(n_points - first);
    *head = avc_msg_table_chunk_t{table, *t.rows, *t.cols, 0, n_points, first, count, 0};
    const uint32_t cells = static_cast<uint32_t>(*t.rows) * *t.cols;
    uint8_t* w = out;
    for (uint32_t k = 0; k < count; ++k) {
        const uint32_t point = first + k;
        memcpy(w, &t.freqs[point], 4);
        w += 4;
        for (uint32_t j = 0; j < cells; ++j) {
            memcpy(w, &t.re[point * cells + j], 4);
            memcpy(w + 4, &t.im[point * cells + j], 4);
            w += 8;
        }
    }
    return static_cast<uint32_t>(w - out);
}

}  // namespace avc
