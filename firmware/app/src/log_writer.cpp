#include "avc/app/log_writer.hpp"

#include <string.h>

#include "avc/app/crc32.hpp"

namespace avc {

static_assert(sizeof(avc_log_record_header_t) == 16, "record header layout");
static_assert(sizeof(avc_log_data_t) == 32, "data block header layout");

void LogWriter::init(hal::FileStore& store, uint8_t* buffer, uint32_t capacity) {
    store_ = &store;
    buffer_ = buffer;
    capacity_ = capacity;
    head_ = tail_ = 0;
    handle_ = -1;
}

bool LogWriter::open(const char* name, uint32_t preallocate_bytes, uint32_t nonce) {
    if (store_ == nullptr || handle_ >= 0) return false;
    handle_ = store_->open(name, true);
    if (handle_ < 0) return false;
    write_errors_ = 0;
    if (preallocate_bytes > 0 && !store_->preallocate(handle_, preallocate_bytes)) ++write_errors_;
    head_ = tail_ = 0;
    seq_ = 0;
    nonce_ = nonce;
    written_ = 0;
    synced_ = 0;
    syncs_ = 0;
    sync_requested_ = false;
    return true;
}

void LogWriter::put(const void* data, uint32_t size) {
    const uint8_t* p = static_cast<const uint8_t*>(data);
    while (size > 0) {
        const uint32_t at = head_ & (capacity_ - 1u);
        uint32_t n = capacity_ - at;
        if (n > size) n = size;
        memcpy(buffer_ + at, p, n);
        head_ += n;
        p += n;
        size -= n;
    }
}

bool LogWriter::append(uint16_t type, const LogPart* parts, int count) {
    if (handle_ < 0) return false;
    uint32_t length = 0;
    for (int i = 0; i < count; ++i) length += parts[i].size;
    if (length > AVC_LOG_MAX_RECORD) return false;
    const uint32_t total = sizeof(avc_log_record_header_t) + length + 4u;
    if (total > free_space()) return false;
    avc_log_record_header_t h{AVC_LOG_MAGIC, type, static_cast<uint16_t>(length), seq_, nonce_};
    uint32_t crc = crc32(reinterpret_cast<const uint8_t*>(&h), sizeof(h));
    put(&h, sizeof(h));
    for (int i = 0; i < count; ++i) {
        crc = crc32_update(crc, static_cast<const uint8_t*>(parts[i].data), parts[i].size);
        put(parts[i].data, parts[i].size);
    }
    uint8_t tail[4];
    put_le32(tail, crc);
    put(tail, 4);
    ++seq_;
    return true;
}

uint32_t LogWriter::service(uint32_t max_sectors) {
    uint32_t sectors = 0;
    while (handle_ >= 0 && sectors < max_sectors && buffered() >= AVC_LOG_SECTOR && !store_->busy()) {
        // tail_ stays sector-aligned and the capacity is a multiple of a sector, so a
        // sector never wraps around the ring.
        const uint8_t* p = buffer_ + (tail_ & (capacity_ - 1u));
        const int32_t n = store_->write(handle_, p, AVC_LOG_SECTOR);
        if (n != AVC_LOG_SECTOR) {
            ++write_errors_;
            break;
        }
        tail_ += AVC_LOG_SECTOR;
        written_ += AVC_LOG_SECTOR;
        ++sectors;
    }
    if (handle_ >= 0 && sync_requested_ && written_ > synced_ && !store_->busy()) {
        if (store_->sync(handle_)) {
            ++syncs_;
            synced_ = written_;
        } else {
            ++write_errors_;
        }
        sync_requested_ = false;
    }
    return sectors;
}

bool LogWriter::close() {
    if (handle_ < 0) return false;
    bool ok = true;
    while (buffered() > 0) {
        const uint32_t at = tail_ & (capacity_ - 1u);
        uint32_t n = buffered() < AVC_LOG_SECTOR ? buffered() : AVC_LOG_SECTOR;
        if (n > capacity_ - at) n = capacity_ - at;
        const int32_t w = store_->write(handle_, buffer_ + at, n);
        if (w != static_cast<int32_t>(n)) {
            ++write_errors_;
            ok = false;
            break;
        }
        tail_ += n;
        written_ += n;
    }
    ok = store_->close(handle_) && ok;
    handle_ = -1;
    head_ = tail_ = 0;
    return ok;
}

bool log_scan(const uint8_t* data, uint64_t size, uint64_t offset, avc_log_scan_t* out) {
    const uint64_t start = offset;
    constexpr uint64_t kHeader = sizeof(avc_log_record_header_t);
    while (offset + kHeader + 4u <= size) {
        if (get_le32(data + offset) != AVC_LOG_MAGIC) {
            ++offset;
            continue;
        }
        avc_log_record_header_t h;
        memcpy(&h, data + offset, sizeof(h));
        const uint64_t end = offset + kHeader + h.length + 4u;
        if (h.length > AVC_LOG_MAX_RECORD || end > size ||
            crc32(data + offset, kHeader + h.length) != get_le32(data + offset + kHeader + h.length)) {
            ++offset;
            continue;
        }
        out->offset = offset;
        out->skipped = offset - start;
        out->type = h.type;
        out->length = h.length;
        out->seq = h.seq;
        out->nonce = h.nonce;
        return true;
    }
    out->offset = size;
    out->skipped = size > start ? size - start : 0;
    out->type = out->length = out->seq = out->nonce = 0;
    return false;
}

}  // namespace avc
