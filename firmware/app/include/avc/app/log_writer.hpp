// Writes log records (shared/avc/log_format.h) through a hal::FileStore.
//
// Records go into a RAM ring first; service() moves whole 512-byte sectors to the store
// only while the store is not busy, so the main loop never waits for the card, and on
// request (every log_sync_blocks data blocks) commits the file to the medium (sync), so
// its length is on the card too: exFAT records the valid length only on sync or close.
// A power cut loses what is still in RAM (the partial sector plus whatever the card was
// behind) and whatever came after the last sync.
// append() never blocks: when the ring is full it refuses, and the caller turns what it
// could not log into a dropout record (the record sequence stays gap-free, so gaps in a
// file always mean damage, never overflow).
#pragma once

#include <stdint.h>

#include "avc/hal/hal.hpp"
#include "avc/log_format.h"

namespace avc {

struct LogPart {
    const void* data;
    uint32_t size;
};

class LogWriter {
public:
    // buffer: capacity bytes, a power of two and a multiple of AVC_LOG_SECTOR.
    void init(hal::FileStore& store, uint8_t* buffer, uint32_t capacity);
    // nonce goes into every record header: another file's records left in reused
    // clusters are never read as this file's.
    bool open(const char* name, uint32_t preallocate_bytes, uint32_t nonce);
    // One record from up to four parts (header structs and arrays written back to back).
    bool append(uint16_t type, const LogPart* parts, int count);
    // Commit what is on the card at the next chance (after the sectors written since).
    void request_sync() { sync_requested_ = true; }
    // Write up to max_sectors whole sectors if the store is free, then a requested sync if
    // it is still free and something was written since the last one. Returns sectors written.
    uint32_t service(uint32_t max_sectors);
    // Everything buffered (the last sector partly filled), then close.
    bool close();

    bool is_open() const { return handle_ >= 0; }
    uint32_t buffered() const { return head_ - tail_; }
    uint32_t free_space() const { return capacity_ - buffered(); }
    uint32_t records() const { return seq_; }
    uint32_t bytes_written() const { return written_; }
    uint32_t write_errors() const { return write_errors_; }
    uint32_t syncs() const { return syncs_; }
    uint32_t nonce() const { return nonce_; }

private:
    void put(const void* data, uint32_t size);
    hal::FileStore* store_ = nullptr;
    uint8_t* buffer_ = nullptr;
    uint32_t capacity_ = 0;
    uint32_t head_ = 0;  // free-running byte counts; index = count & (capacity - 1)
    uint32_t tail_ = 0;
    int32_t handle_ = -1;
    uint32_t seq_ = 0;
    uint32_t nonce_ = 0;
    uint32_t written_ = 0;
    uint32_t synced_ = 0;  // bytes on the card at the last sync
    uint32_t syncs_ = 0;
    bool sync_requested_ = false;
    uint32_t write_errors_ = 0;
};

// Finds the next intact record in data[offset, size): a magic word, a sane length and a
// matching CRC. Returns false when none is left (out->skipped then counts the rest).
bool log_scan(const uint8_t* data, uint64_t size, uint64_t offset, avc_log_scan_t* out);

}  // namespace avc
