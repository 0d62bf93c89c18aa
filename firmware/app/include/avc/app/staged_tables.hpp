// The tables staged on the board (secondary path, transmissibility), filled chunk by
// chunk over the link (TABLE_WRITE) or by the on-board identification, and handed to the
// controller by SET_CONFIG. A table is usable only once every one of its points has
// arrived, whatever order the chunks came in; a chunk at point 0 starts a new table.
#pragma once

#include <stdint.h>

#include "avc/app/device_error.hpp"
#include "avc/app/identifier.hpp"
#include "avc/protocol.h"

namespace avc {

class StagedTables {
public:
    void init(PathTable& secondary, ScalarTable& transmissibility);
    // One TABLE_WRITE chunk (header and its payload after the header, size checked by
    // the caller against the header); false and why when it does not fit the table.
    bool write(const avc_msg_table_chunk_t& c, const uint8_t* data, DeviceError* error);
    // One TABLE_READ answer body after its header; returns the bytes written to out.
    uint32_t read(uint8_t table, uint16_t first, uint16_t count, uint8_t* out, avc_msg_table_chunk_t* head,
                  DeviceError* error) const;

    PathTable& secondary() { return *secondary_; }
    const PathTable& secondary() const { return *secondary_; }
    const ScalarTable& transmissibility() const { return *transmissibility_; }
    // A table being written whose points have not all arrived (n_points is 0 then).
    bool incomplete(uint8_t table) const { return table < 2 && in_progress_[table] != 0; }
    // A table emptied (a refused configuration's tables are not kept for a later one).
    void discard(uint8_t table);
    // The identification refilled the secondary path: it is complete as it stands.
    void mark_secondary_complete() { in_progress_[AVC_TABLE_SECONDARY] = 0; }

private:
    struct View {
        float* freqs;
        float* re;
        float* im;
        uint16_t* n_points;
        uint8_t* rows;
        uint8_t* cols;
        int max_rows;
        int max_cols;
    };
    bool view(uint8_t table, View* out) const;

    PathTable* secondary_ = nullptr;
    ScalarTable* transmissibility_ = nullptr;
    // Per table: points received of the table in progress, and its size (0: none).
    uint32_t received_[2][AVC_MAX_TABLE_POINTS / 32] = {};
    uint16_t in_progress_[2] = {0, 0};
};

}  // namespace avc
