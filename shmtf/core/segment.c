/* Layout arithmetic and header validation (docs/format.md, "Header" and "Validation"). */
#include "segment.h"

static uint64_t round_up(uint64_t v, uint64_t to) { return (v + to - 1) / to * to; }

uint64_t shmtf_samples_offset(uint32_t name_capacity) {
    return round_up((uint64_t)F_NAME + name_capacity, 64);
}

uint64_t shmtf_frame_stride(uint32_t name_capacity, uint32_t ring_capacity) {
    return round_up(shmtf_samples_offset(name_capacity) + (uint64_t)ring_capacity * SHMTF_SAMPLE_SIZE, 64);
}

uint64_t shmtf_segment_size(uint32_t max_frames, uint32_t name_capacity, uint32_t ring_capacity) {
    return round_up(SHMTF_HEADER_SIZE + (uint64_t)max_frames * shmtf_frame_stride(name_capacity, ring_capacity),
                    4096);
}

const char SEG_ERR_VERSION[] = "format version mismatch";

const char *seg_validate(seg_t *seg, uint8_t *base, uint64_t size, uint32_t *version_out) {
    *version_out = 0;
    if (size < SHMTF_HEADER_SIZE) return "segment is smaller than a header";
    if (((uintptr_t)base & 63) != 0) return "segment mapping is not 64-byte aligned";
    if (memcmp(base + H_MAGIC, SHMTF_MAGIC, SHMTF_MAGIC_LEN) != 0) return "bad magic: not an shmtf segment";
    uint32_t version = ld32(base + H_VERSION);
    *version_out = version;
    if (version != SHMTF_FORMAT_VERSION) return SEG_ERR_VERSION;
    if (ld32(base + H_HEADER_SIZE) != SHMTF_HEADER_SIZE) return "bad header size";
    uint32_t max_frames = ld32(base + H_MAX_FRAMES);
    uint32_t ring = ld32(base + H_RING_CAPACITY);
    uint32_t name_cap = ld32(base + H_NAME_CAPACITY);
    if (max_frames == 0 || max_frames > SHMTF_MAX_FRAMES_LIMIT) return "frame capacity out of range";
    if (ring < 2 || ring > SHMTF_MAX_RING_LIMIT) return "ring capacity out of range";
    if (name_cap == 0 || name_cap > SHMTF_MAX_NAME_LIMIT || name_cap % 8 != 0)
        return "name capacity out of range";
    uint64_t stride = shmtf_frame_stride(name_cap, ring);
    if (ld32(base + H_FRAME_STRIDE) != stride) return "frame stride does not match the capacities";
    if (ld64(base + H_FRAMES_OFFSET) != SHMTF_HEADER_SIZE) return "bad frames offset";
    uint64_t need = shmtf_segment_size(max_frames, name_cap, ring);
    if (ld64(base + H_SEGMENT_SIZE) != need) return "segment size field does not match the capacities";
    if (size < need) return "segment is truncated";
    int64_t cache_time = (int64_t)ld64(base + H_CACHE_TIME);
    if (cache_time <= 0) return "cache time must be positive";
    seg->base = base;
    seg->size = size;
    seg->max_frames = max_frames;
    seg->ring_capacity = ring;
    seg->name_capacity = name_cap;
    seg->frame_stride = (uint32_t)stride;
    seg->frames_offset = SHMTF_HEADER_SIZE;
    seg->samples_offset = shmtf_samples_offset(name_cap);
    seg->cache_time_ns = cache_time;
    seg->incarnation = ld64(base + H_INCARNATION);
    return NULL;
}
