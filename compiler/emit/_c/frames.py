"""The fixed C's frame layer: the protocol's id offsets and status flags as macros, the
writers of an answer frame and of an ERROR frame, and the NEXT / NEXT_SET answers (with the
next-trial choice only) — what :mod:`.handler` answers with (``gx_`` / ``GX_`` stand for
the prefix; PROTOCOL.md is the specification).
"""

__all__ = ["FRAMES"]

# --- the frame handler's frames ------------------------------------------------------------------
FRAMES = r"""
/* ---- the frame handler (PROTOCOL.md) ----------------------------------------------------- */

#define GX_F_NOVEL 0x01u
#define GX_F_MARGINAL 0x02u
#define GX_F_TIE 0x04u
#define GX_F_MISFIT 0x04u         /* INTERVAL_RESP's bit 2 (TIE elsewhere) */
#define GX_F_DEFAULT_NETWORK 0x08u
#define GX_OFF_STABILITY 0x00u
#define GX_OFF_PDA 0x01u
#define GX_OFF_PEA 0x02u
#define GX_OFF_BEST 0x03u
#define GX_OFF_INFO 0x04u
#define GX_OFF_ANNOUNCE 0x05u
#define GX_OFF_INTERVAL 0x06u
#define GX_OFF_NEXT 0x07u
#define GX_OFF_NEXT_SET 0x08u
#define GX_OFF_RESPONSE 0x10u
#define GX_OFF_ERROR 0x1Fu
#if GX_HAS_NEXT
#define GX_LAST_REQUEST GX_OFF_NEXT_SET
#elif GX_HAS_INTERVAL
#define GX_LAST_REQUEST GX_OFF_INTERVAL
#else
#define GX_LAST_REQUEST GX_OFF_ANNOUNCE
#endif
#define GX_NEXT_MODES 3u

/* an answer frame on base + off: DLC 8, seq first, everything else 0 */
static gx_frame *gx_put(gx_frame *f, unsigned off, unsigned seq)
{
    unsigned k;
    f->id = (uint16_t)(GX_BASE_ID + off);
    f->dlc = 8u;
    f->data[0] = (uint8_t)seq;
    for (k = 1u; k < 8u; ++k) {
        f->data[k] = 0u;
    }
    return f;
}

static void gx_put16(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
}

static int gx_refuse(gx_frame *out, unsigned seq, unsigned code, unsigned request,
                     unsigned field, unsigned value)
{
    gx_put(out, GX_OFF_ERROR, seq);
    out->data[1] = (uint8_t)code;
    out->data[2] = (uint8_t)request;
    out->data[3] = (uint8_t)field;
    out->data[4] = (uint8_t)(value & 0xFFu);
    return 1;
}

/* code nibble k of a request: bytes 3.., low nibble first */
static unsigned gx_nibble(const uint8_t *data, unsigned k)
{
    return ((unsigned)data[3u + (k >> 1)] >> ((k & 1u) * 4u)) & 0x0Fu;
}

#if GX_HAS_NEXT
/* The NEXT_RESP / NEXT_SET_RESP frame from a stored next-trial row: per mode (action, score,
   gain, reason); NOVEL when the reason is "never tried", TIE from the reason's bit 8. */
static int gx_next_answer(gx_frame *out, unsigned off, unsigned seq, unsigned flags,
                          const gx_block *b, uint32_t at, unsigned mode, unsigned object)
{
    uint32_t reason = gx_value(b, at + 4u * mode + 3u);
    flags &= ~GX_F_NOVEL;
    if ((reason & 0xFFu) == 1u) {
        flags |= GX_F_NOVEL;
    }
    if (reason & 0x100u) {
        flags |= GX_F_TIE;
    }
    gx_put(out, off + GX_OFF_RESPONSE, seq);
    out->data[1] = (uint8_t)flags;
    out->data[2] = (uint8_t)gx_value(b, at + 4u * mode);
    out->data[3] = (uint8_t)object;
    out->data[4] = (uint8_t)((reason & 0x0Fu) | mode << 4);
    gx_put16(&out->data[5], gx_value(b, at + 4u * mode + 2u));
    out->data[7] = (uint8_t)(gx_value(b, at + 4u * mode + 1u) >> 8);
    return 1;
}

/* NEXT_SET: the best of at most 32 catalog candidates (bit k of the mask = id first + k);
   exploit and explore compare scores, mix compares the gains of the choices. */
static int gx_next_set(const uint8_t data[8], unsigned seq, gx_frame *out)
{
    const gx_block *b;
    uint32_t mask, at, key, best_key = 0u, best_at = 0u;
    unsigned mode = data[2] & 0x0Fu, net = data[1], k, id, flags = 0u, best = 0xFFFFu;
    const gx_block *best_b = 0;
    (void)b; (void)at; (void)key; (void)best_key; (void)best_at; (void)best_b; /* no catalog */
    mask = (uint32_t)data[4] | (uint32_t)data[5] << 8 | (uint32_t)data[6] << 16
           | (uint32_t)data[7] << 24;
    if (mode >= GX_NEXT_MODES) {
        return gx_refuse(out, seq, GX_E_VALUE_OUT_OF_RANGE, GX_OFF_NEXT_SET, 2u, mode);
    }
    if (mask == 0u) {
        return gx_refuse(out, seq, GX_E_VALUE_OUT_OF_RANGE, GX_OFF_NEXT_SET, 4u, 0u);
    }
    for (k = 0u; k < 32u; ++k) {
        id = data[3] + k;
        /* id + 1 > N rather than id >= N: with no catalog, N is 0 and -Wtype-limits objects */
        if ((mask >> k & 1u) && id + 1u > GX_N_CATALOG) {
            return gx_refuse(out, seq, GX_E_UNKNOWN_OBJECT, GX_OFF_NEXT_SET, 4u, id);
        }
    }
    if (net == 0xFFu) {
        net = GX_DEFAULT_NETWORK;
        flags |= GX_F_DEFAULT_NETWORK;
    } else if (net >= GX_N_NETWORKS) {
        return gx_refuse(out, seq, GX_E_UNKNOWN_NETWORK, GX_OFF_NEXT_SET, 1u, net);
    }
#if GX_N_CATALOG > 0
    for (k = 0u; k < 32u; ++k) {
        if (!(mask >> k & 1u)) {
            continue;
        }
        id = data[3] + k;
        if (gx_locate(net, GX_KIND_NEXT, gx_catalog_ext[id], 0u, &b, &at) != GX_OK) {
            return gx_refuse(out, seq, GX_E_INTERNAL, GX_OFF_NEXT_SET, 0xFFu, 0u);
        }
        key = gx_value(b, at + 4u * mode + (mode == 2u ? 2u : 1u));
        if (best == 0xFFFFu || key > best_key) {
            best = id;
            best_key = key;
            best_b = b;
            best_at = at;
        }
    }
#endif
    if (best_b == 0) {
        return gx_refuse(out, seq, GX_E_INTERNAL, GX_OFF_NEXT_SET, 0xFFu, 0u);
    }
    return gx_next_answer(out, GX_OFF_NEXT_SET, seq, flags, best_b, best_at, mode, best);
}
#endif
"""
