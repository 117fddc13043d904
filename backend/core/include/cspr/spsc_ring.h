/* Lock-free single-producer single-consumer ring of fixed-size records (C11 atomics, no allocation after init).
 * One thread pushes, one thread pops; the real-time loop never blocks on the other side: a full ring drops the
 * record (and counts it). Capacity is a power of two. */
#ifndef CSPR_SPSC_RING_H
#define CSPR_SPSC_RING_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef struct {
    _Atomic uint64_t head;   /* next slot to write (producer) */
    _Atomic uint64_t tail;   /* next slot to read (consumer) */
    _Atomic uint64_t dropped;/* pushes refused because the ring was full */
    uint64_t mask;           /* capacity - 1 */
    size_t record_size;      /* bytes per record */
    unsigned char *slots;    /* capacity * record_size bytes, owned by the caller */
} cspr_spsc_ring;

static inline void cspr_spsc_init(cspr_spsc_ring *r, void *storage, uint64_t capacity_pow2, size_t record_size)
{
    atomic_store(&r->head, 0);
    atomic_store(&r->tail, 0);
    atomic_store(&r->dropped, 0);
    r->mask = capacity_pow2 - 1;
    r->record_size = record_size;
    r->slots = storage;
}

/* Producer: copy rec in; 0 if full (dropped). */
static inline int cspr_spsc_push(cspr_spsc_ring *r, const void *rec)
{
    const uint64_t h = atomic_load_explicit(&r->head, memory_order_relaxed);
    const uint64_t t = atomic_load_explicit(&r->tail, memory_order_acquire);
    if (h - t > r->mask) {
        atomic_fetch_add_explicit(&r->dropped, 1, memory_order_relaxed);
        return 0;
    }
    memcpy(r->slots + (h & r->mask) * r->record_size, rec, r->record_size);
    atomic_store_explicit(&r->head, h + 1, memory_order_release);
    return 1;
}

/* Consumer: copy the oldest record out; 0 if empty. */
static inline int cspr_spsc_pop(cspr_spsc_ring *r, void *rec)
{
    const uint64_t t = atomic_load_explicit(&r->tail, memory_order_relaxed);
    const uint64_t h = atomic_load_explicit(&r->head, memory_order_acquire);
    if (t == h) return 0;
    memcpy(rec, r->slots + (t & r->mask) * r->record_size, r->record_size);
    atomic_store_explicit(&r->tail, t + 1, memory_order_release);
    return 1;
}

#endif
