// Link framing and log records: CRC, COBS, the frame decoder's damage handling, the log
// writer's sector discipline and the record scanner's recovery. Expectations come from
// the published check values and vectors, and from the data the test itself wrote.
#include <gtest/gtest.h>
#include <string.h>

#include <algorithm>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "avc/app/cobs.hpp"
#include "avc/app/crc32.hpp"
#include "avc/app/frame_codec.hpp"
#include "avc/app/log_writer.hpp"

namespace {

using Bytes = std::vector<uint8_t>;

Bytes encode(const Bytes& in) {
    Bytes out(avc::cobs_max_encoded(in.size()));
    out.resize(avc::cobs_encode(in.data(), in.size(), out.data()));
    return out;
}

TEST(Crc32, StandardCheckValue) {
    // CRC-32/ISO-HDLC check value of "123456789".
    const char* text = "123456789";
    EXPECT_EQ(avc::crc32(reinterpret_cast<const uint8_t*>(text), 9), 0xCBF43926u);
    // Continuation equals one pass.
    const uint32_t part = avc::crc32_update(0, reinterpret_cast<const uint8_t*>(text), 4);
    EXPECT_EQ(avc::crc32_update(part, reinterpret_cast<const uint8_t*>(text) + 4, 5), 0xCBF43926u);
}

TEST(Cobs, PublishedVectors) {
    // Cheshire & Baker's scheme, vectors as listed in the COBS literature.
    EXPECT_EQ(encode({0x00}), (Bytes{0x01, 0x01}));
    EXPECT_EQ(encode({0x00, 0x00}), (Bytes{0x01, 0x01, 0x01}));
    EXPECT_EQ(encode({0x00, 0x11, 0x00}), (Bytes{0x01, 0x02, 0x11, 0x01}));
    EXPECT_EQ(encode({0x11, 0x22, 0x00, 0x33}), (Bytes{0x03, 0x11, 0x22, 0x02, 0x33}));
    EXPECT_EQ(encode({0x11, 0x22, 0x33, 0x44}), (Bytes{0x05, 0x11, 0x22, 0x33, 0x44}));
    EXPECT_EQ(encode({0x11, 0x00, 0x00, 0x00}), (Bytes{0x02, 0x11, 0x01, 0x01, 0x01}));
    Bytes run(254);
    for (int i = 0; i < 254; ++i) run[i] = static_cast<uint8_t>(i + 1);
    Bytes expect{0xFF};
    expect.insert(expect.end(), run.begin(), run.end());
    EXPECT_EQ(encode(run), expect);  // no empty block after a full one at the end
    Bytes with_zero = run;
    with_zero.insert(with_zero.begin(), 0x00);
    Bytes expect_zero{0x01, 0xFF};
    expect_zero.insert(expect_zero.end(), run.begin(), run.end());
    EXPECT_EQ(encode(with_zero), expect_zero);
}

TEST(Cobs, RoundTripHasNoZerosAndStaysWithinBound) {
    std::mt19937 rng(5);
    for (int trial = 0; trial < 2000; ++trial) {
        Bytes in(rng() % 1200);
        const bool sparse = trial % 3 == 0;
        for (auto& b : in) b = sparse ? static_cast<uint8_t>(rng() % 4 == 0 ? 0 : rng()) : static_cast<uint8_t>(rng());
        const Bytes enc = encode(in);
        ASSERT_LE(enc.size(), avc::cobs_max_encoded(in.size()));
        for (uint8_t b : enc) ASSERT_NE(b, 0);
        Bytes out(in.size() + 1);
        const long n = avc::cobs_decode(enc.data(), enc.size(), out.data(), out.size());
        ASSERT_EQ(n, static_cast<long>(in.size()));
        out.resize(in.size());
        ASSERT_EQ(out, in);
    }
}

TEST(Cobs, RejectsMalformedInput) {
    uint8_t out[16];
    const uint8_t zero_inside[] = {0x03, 0x11, 0x00};
    EXPECT_LT(avc::cobs_decode(zero_inside, 3, out, sizeof(out)), 0);
    const uint8_t runs_past_end[] = {0x05, 0x11, 0x22};
    EXPECT_LT(avc::cobs_decode(runs_past_end, 3, out, sizeof(out)), 0);
    const uint8_t too_long[] = {0x05, 1, 2, 3, 4};
    EXPECT_LT(avc::cobs_decode(too_long, 5, out, 2), 0);
}

Bytes frame_bytes(uint16_t seq, uint8_t command, const Bytes& payload) {
    avc_frame_header_t h{AVC_PROTOCOL_VERSION, AVC_KIND_REQUEST, seq, 0, command, 0, 0};
    Bytes out(AVC_LINK_MAX_ENCODED);
    out.resize(avc::encode_frame(h, payload.data(), payload.size(), out.data()));
    return out;
}

struct Decoded {
    int frames = 0;
    int errors = 0;
    std::map<int, int> reasons;
    std::vector<std::pair<uint16_t, Bytes>> got;
};

Decoded feed(avc::FrameDecoder& d, const Bytes& stream) {
    Decoded r;
    for (uint8_t b : stream) {
        const avc::FrameResult res = d.push(b);
        if (res == avc::FrameResult::kFrame) {
            ++r.frames;
            const avc::Frame& f = d.frame();
            r.got.emplace_back(f.header.seq, Bytes(f.payload, f.payload + f.header.length));
        } else if (res == avc::FrameResult::kError) {
            ++r.errors;
            ++r.reasons[d.error()];
        }
    }
    return r;
}

TEST(FrameDecoder, RoundTripAtEverySize) {
    avc::FrameDecoder d;
    for (uint32_t size = 0; size <= AVC_LINK_MAX_PAYLOAD; size += size < 600 ? 1 : 97) {
        Bytes payload(size);
        for (uint32_t i = 0; i < size; ++i) payload[i] = static_cast<uint8_t>((i * 37 + size) & (i % 5 ? 0xFF : 0));
        const Decoded r = feed(d, frame_bytes(static_cast<uint16_t>(size), 9, payload));
        ASSERT_EQ(r.frames, 1) << size;
        ASSERT_EQ(r.got[0].second, payload);
    }
    Bytes too_big(AVC_LINK_MAX_PAYLOAD + 1);
    avc_frame_header_t h{};
    uint8_t out[AVC_LINK_MAX_ENCODED];
    EXPECT_EQ(avc::encode_frame(h, too_big.data(), too_big.size(), out), 0u);
}

TEST(FrameDecoder, EveryBitFlipIsDetectedAndCostsOneFrame) {
    const Bytes payload{1, 2, 3, 0, 0, 250, 7, 8, 9, 10, 0, 12};
    const Bytes good = frame_bytes(41, 3, payload);
    const Bytes next = frame_bytes(42, 3, payload);
    int detected = 0;
    for (size_t i = 0; i < good.size(); ++i) {
        for (int bit = 0; bit < 8; ++bit) {
            Bytes damaged = good;
            damaged[i] ^= static_cast<uint8_t>(1u << bit);
            avc::FrameDecoder d;
            Bytes stream = damaged;
            stream.insert(stream.end(), next.begin(), next.end());
            const Decoded r = feed(d, stream);
            // The damaged frame never comes out as a frame; the next one does, unless the
            // flip hit the delimiter, which merges the two into one damaged frame.
            for (const auto& g : r.got) ASSERT_EQ(g.first, 42) << "byte " << i << " bit " << bit;
            if (i + 1 < good.size()) {
                ASSERT_EQ(r.frames, 1) << "byte " << i << " bit " << bit;
            }
            detected += r.errors > 0 ? 1 : 0;
        }
    }
    // A flip that creates a zero byte splits the frame: still detected (as two errors).
    EXPECT_EQ(detected, static_cast<int>(good.size() * 8));
}

TEST(FrameDecoder, DroppedBytesAndGarbageCostOnlyTheirFrame) {
    std::mt19937 rng(11);
    avc::FrameDecoder d;
    Bytes stream;
    int damaged = 0;
    for (uint16_t seq = 0; seq < 400; ++seq) {
        Bytes payload(rng() % 300);
        for (auto& b : payload) b = static_cast<uint8_t>(rng());
        Bytes f = frame_bytes(seq, 1, payload);
        if (seq % 7 == 3) {
            f.erase(f.begin() + static_cast<long>(rng() % (f.size() - 1)));  // one byte lost (not the delimiter)
            ++damaged;
        }
        stream.insert(stream.end(), f.begin(), f.end());
        if (seq % 50 == 0) {
            for (int k = 0; k < 3000; ++k) stream.push_back(static_cast<uint8_t>(rng() | 1));  // noise, no delimiter
            stream.push_back(0);
        }
    }
    Decoded r = feed(d, stream);
    EXPECT_EQ(r.frames, 400 - damaged);
    EXPECT_EQ(r.errors, damaged + 8);  // each lost byte, each oversize noise burst
    EXPECT_EQ(r.reasons[AVC_LINK_ERR_COBS] + r.reasons[AVC_LINK_ERR_CRC] + r.reasons[AVC_LINK_ERR_LENGTH], r.errors);
}

TEST(FrameDecoder, WrongVersionAndLengthAreNamed) {
    avc::FrameDecoder d;
    uint8_t raw[64];
    avc_frame_header_t h{static_cast<uint8_t>(AVC_PROTOCOL_VERSION + 1), AVC_KIND_REQUEST, 1, 0, 1, 0, 0};
    memcpy(raw, &h, sizeof(h));
    avc::put_le32(raw + sizeof(h), avc::crc32(raw, sizeof(h)));
    Bytes enc = encode(Bytes(raw, raw + sizeof(h) + 4));
    enc.push_back(0);
    Decoded r = feed(d, enc);
    EXPECT_EQ(r.reasons[AVC_LINK_ERR_VERSION], 1);
    h.version = AVC_PROTOCOL_VERSION;
    h.length = 5;  // no payload follows
    memcpy(raw, &h, sizeof(h));
    avc::put_le32(raw + sizeof(h), avc::crc32(raw, sizeof(h)));
    enc = encode(Bytes(raw, raw + sizeof(h) + 4));
    enc.push_back(0);
    r = feed(d, enc);
    EXPECT_EQ(r.reasons[AVC_LINK_ERR_LENGTH], 1);
}

// A file store in memory that can report "busy" to check the writer's discipline.
class MemoryStore final : public avc::hal::FileStore {
public:
    int32_t open(const char* name, bool for_writing) override {
        current = name;
        if (for_writing) files[current].clear();
        position = 0;
        return files.count(current) ? 0 : -1;
    }
    int32_t write(int32_t, const uint8_t* data, uint32_t size) override {
        writes.push_back(size);
        Bytes& f = files[current];
        f.insert(f.end(), data, data + size);
        return static_cast<int32_t>(size);
    }
    int32_t read(int32_t, uint8_t* data, uint32_t capacity) override {
        const Bytes& f = files[current];
        const uint32_t n = static_cast<uint32_t>(std::min<size_t>(capacity, f.size() - position));
        memcpy(data, f.data() + position, n);
        position += n;
        return static_cast<int32_t>(n);
    }
    bool seek(int32_t, uint32_t offset) override {
        position = offset;
        return true;
    }
    bool preallocate(int32_t, uint32_t) override { return true; }
    bool sync(int32_t) override {
        syncs_at.push_back(files[current].size());
        return true;
    }
    bool close(int32_t) override { return true; }
    bool remove(const char* name) override { return files.erase(name) > 0; }
    bool exists(const char* name) override { return files.count(name) > 0; }
    bool entry(uint32_t, char*, uint32_t, uint32_t*) override { return false; }
    bool busy() override { return is_busy; }

    std::map<std::string, Bytes> files;
    std::string current;
    size_t position = 0;
    std::vector<uint32_t> writes;
    std::vector<size_t> syncs_at;  // file length at each sync
    bool is_busy = false;
};

struct WrittenLog {
    Bytes bytes;
    std::vector<uint64_t> offsets;  // of every record
    std::vector<uint32_t> sizes;
};

WrittenLog write_log(int records, MemoryStore& store, uint32_t seed = 3) {
    static uint8_t buffer[1u << 14];
    avc::LogWriter w;
    w.init(store, buffer, sizeof(buffer));
    EXPECT_TRUE(w.open("x.avclog", 0, 0xC0FFEEu));
    std::mt19937 rng(seed);
    WrittenLog out;
    uint64_t offset = 0;
    for (int i = 0; i < records; ++i) {
        Bytes payload(8 + rng() % 300);
        for (auto& b : payload) b = static_cast<uint8_t>(rng());
        // Make the payload hold the magic sometimes: the scanner must not be fooled.
        if (i % 5 == 0) avc::put_le32(payload.data() + 2, AVC_LOG_MAGIC);
        const avc::LogPart part{payload.data(), static_cast<uint32_t>(payload.size())};
        EXPECT_TRUE(w.append(AVC_LOG_DATA, &part, 1));
        out.offsets.push_back(offset);
        const uint32_t size = static_cast<uint32_t>(sizeof(avc_log_record_header_t) + payload.size() + 4);
        out.sizes.push_back(size);
        offset += size;
        w.service(4);
    }
    EXPECT_TRUE(w.close());
    out.bytes = store.files["x.avclog"];
    EXPECT_EQ(out.bytes.size(), offset);
    return out;
}

std::vector<uint32_t> scan_all(const Bytes& data) {
    std::vector<uint32_t> seqs;
    uint64_t offset = 0;
    avc_log_scan_t s;
    while (avc::log_scan(data.data(), data.size(), offset, &s)) {
        seqs.push_back(s.seq);
        offset = s.offset + sizeof(avc_log_record_header_t) + s.length + 4;
    }
    return seqs;
}

TEST(LogWriter, WritesWholeSectorsOnlyWhileTheStoreIsFree) {
    MemoryStore store;
    static uint8_t buffer[1u << 13];
    avc::LogWriter w;
    w.init(store, buffer, sizeof(buffer));
    ASSERT_TRUE(w.open("s.avclog", 0, 0xC0FFEEu));
    Bytes payload(100, 0x5A);
    const avc::LogPart part{payload.data(), 100};
    store.is_busy = true;
    int accepted = 0;
    while (w.append(AVC_LOG_EVENT, &part, 1)) {
        ++accepted;
        EXPECT_EQ(w.service(100), 0u);  // busy: nothing written, nothing lost
    }
    EXPECT_EQ(accepted, static_cast<int>(sizeof(buffer) / 120));  // the buffer full, then refusals
    EXPECT_TRUE(store.writes.empty());
    store.is_busy = false;
    EXPECT_GT(w.service(100), 0u);
    for (uint32_t size : store.writes) EXPECT_EQ(size, static_cast<uint32_t>(AVC_LOG_SECTOR));
    ASSERT_TRUE(w.close());
    const std::vector<uint32_t> seqs = scan_all(store.files["s.avclog"]);
    ASSERT_EQ(seqs.size(), static_cast<size_t>(accepted));
    for (int i = 0; i < accepted; ++i) EXPECT_EQ(seqs[i], static_cast<uint32_t>(i));
}

TEST(LogWriter, SyncsWhatReachedTheCardOnlyWhileTheStoreIsFree) {
    MemoryStore store;
    static uint8_t buffer[1u << 13];
    avc::LogWriter w;
    w.init(store, buffer, sizeof(buffer));
    ASSERT_TRUE(w.open("y.avclog", 0, 1u));
    Bytes payload(1000, 0x33);
    const avc::LogPart part{payload.data(), 1000};
    ASSERT_TRUE(w.append(AVC_LOG_DATA, &part, 1));
    w.request_sync();
    store.is_busy = true;
    w.service(8);
    EXPECT_TRUE(store.syncs_at.empty());  // busy: neither sectors nor the sync
    store.is_busy = false;
    w.service(8);
    ASSERT_EQ(store.syncs_at.size(), 1u);
    EXPECT_EQ(store.syncs_at[0], 512u);  // the one whole sector that was written
    EXPECT_EQ(w.syncs(), 1u);
    // Nothing new on the card: a second request waits for the next sector.
    w.request_sync();
    w.service(8);
    EXPECT_EQ(store.syncs_at.size(), 1u);
    ASSERT_TRUE(w.append(AVC_LOG_DATA, &part, 1));
    w.service(8);
    EXPECT_EQ(store.syncs_at.size(), 2u);
    EXPECT_EQ(store.syncs_at[1], 1536u);  // 2 x 1020 bytes buffered: three whole sectors written
}

TEST(LogScan, TruncationAtEveryByteOfTheLastRecordsKeepsAllCompleteOnes) {
    MemoryStore store;
    const WrittenLog log = write_log(60, store);
    const size_t first_cut = log.offsets[log.offsets.size() - 4];
    for (size_t cut = first_cut; cut <= log.bytes.size(); ++cut) {
        const Bytes part(log.bytes.begin(), log.bytes.begin() + static_cast<long>(cut));
        size_t complete = 0;
        while (complete < log.offsets.size() && log.offsets[complete] + log.sizes[complete] <= cut) ++complete;
        const std::vector<uint32_t> seqs = scan_all(part);
        ASSERT_EQ(seqs.size(), complete) << "cut at " << cut;
        for (size_t i = 0; i < complete; ++i) ASSERT_EQ(seqs[i], i);
    }
}

TEST(LogScan, BitFlipsLoseExactlyTheRecordsTheyHit) {
    MemoryStore store;
    const WrittenLog log = write_log(200, store, 9);
    std::mt19937 rng(21);
    for (int trial = 0; trial < 200; ++trial) {
        Bytes damaged = log.bytes;
        std::vector<bool> hit(log.offsets.size(), false);
        const int flips = 1 + static_cast<int>(rng() % 6);
        for (int k = 0; k < flips; ++k) {
            const size_t at = rng() % damaged.size();
            damaged[at] ^= static_cast<uint8_t>(1u << (rng() % 8));
            const size_t record = static_cast<size_t>(
                std::upper_bound(log.offsets.begin(), log.offsets.end(), at) - log.offsets.begin() - 1);
            hit[record] = true;
        }
        std::vector<uint32_t> expect;
        for (size_t i = 0; i < hit.size(); ++i) {
            if (!hit[i]) expect.push_back(static_cast<uint32_t>(i));
        }
        ASSERT_EQ(scan_all(damaged), expect) << "trial " << trial;
    }
}

}  // namespace
