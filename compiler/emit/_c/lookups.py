"""The fixed C's lookups: a block's values, a network's block of a kind, codes → extended
indices, the catalog, and the schema check (``gx_`` / ``GX_`` stand for the prefix).

Placed after the generated data and ``gx_obj_row`` / ``gx_act_row`` in the source; every
kind's accessor (:mod:`.answers`) and the frame handler read the blocks through these.
"""

__all__ = ["LOOKUPS"]

# --- generic lookups (after the generated data and gx_obj_row / gx_act_row) ------------------
LOOKUPS = r"""
/* ---- lookups --------------------------------------------------------------------------- */

static uint32_t gx_value(const gx_block *b, uint32_t i)
{
    switch (b->width) {
    case 1u:
        return ((const uint8_t *)b->data)[i];
    case 2u:
        return ((const uint16_t *)b->data)[i];
    default:
        return ((const uint32_t *)b->data)[i];
    }
}

#if GX_N_OUTCOMES > 3
/* A goal row from the table's u16 fixed point (sums to 65535) to the wire's u8 (sums to
   exactly 255): floor, then the missing units to the largest remainders, lower index first
   on ties -- the Python runtime's rescale(), integer only. */
static void gx_row_u8(const gx_block *b, uint32_t at, uint8_t *dst)
{
    uint32_t q[GX_N_OUTCOMES], rem[GX_N_OUTCOMES], total = 0u, v;
    unsigned k, j, best, given;
    uint8_t used[GX_N_OUTCOMES];
    for (k = 0u; k < GX_N_OUTCOMES; ++k) {
        v = gx_value(b, at + k) * 255u;
        q[k] = v / 65535u;
        rem[k] = v % 65535u;
        total += q[k];
        used[k] = 0u;
    }
    for (given = 0u; total + given < 255u && given < GX_N_OUTCOMES; ++given) {
        best = GX_N_OUTCOMES;
        for (j = 0u; j < GX_N_OUTCOMES; ++j) {
            if (!used[j] && (best == GX_N_OUTCOMES || rem[j] > rem[best])) {
                best = j;
            }
        }
        used[best] = 1u;
        q[best] += 1u;
    }
    for (k = 0u; k < GX_N_OUTCOMES; ++k) {
        dst[k] = (uint8_t)q[k];
    }
}
#endif

/* The block of a kind in a network and the index of the first value of the row of
   (obj_ext, act_ext); act_ext is ignored by object-only kinds. */
static int gx_locate(unsigned net, unsigned kind, uint32_t obj_ext, uint32_t act_ext,
                     const gx_block **block, uint32_t *at)
{
    const gx_block *b;
    unsigned ref;
    if (net == GX_NET_DEFAULT) {
        net = GX_DEFAULT_NETWORK;
    } else if (net >= GX_N_NETWORKS) {
        return GX_E_UNKNOWN_NETWORK;
    }
    if (kind >= GX_N_KINDS) {
        return GX_E_NO_BLOCK;
    }
    if (obj_ext >= GX_N_OBJECT_POINTS) {
        return GX_E_VALUE_OUT_OF_RANGE;
    }
    if (!gx_kind_has_action[kind]) {
        act_ext = 0u;
    } else if (act_ext >= GX_N_ACTION_POINTS) {
        return GX_E_VALUE_OUT_OF_RANGE;
    }
    ref = gx_network_blocks[net][kind];
    if (ref >= GX_N_BLOCKS) {
        return GX_E_NO_BLOCK;
    }
    b = &gx_blocks[ref];
    *at = (gx_obj_row(b->strides, obj_ext) + gx_act_row(b->strides + GX_N_OBJECT_VARS, act_ext))
          * b->row_len;
    *block = b;
    return GX_OK;
}

int gx_row_ext(unsigned net, unsigned kind, uint32_t obj_ext, uint32_t act_ext,
               uint32_t *out, unsigned n_out)
{
    const gx_block *b;
    uint32_t at;
    unsigned k;
    int r = gx_locate(net, kind, obj_ext, act_ext, &b, &at);
    if (r != GX_OK) {
        return r;
    }
    for (k = 0u; k < b->row_len && k < n_out; ++k) {
        out[k] = gx_value(b, at + k);
    }
    return GX_OK;
}

unsigned gx_row_len(unsigned kind)
{
    return kind < GX_N_KINDS ? gx_kind_row_len[kind] : 0u;
}

int gx_kind_by_action(unsigned kind)
{
    return kind < GX_N_KINDS && gx_kind_has_action[kind];
}

/* ---- codes -> extended indices ----------------------------------------------------------- */

int gx_object_index(const uint8_t codes[GX_N_OBJECT_VARS], uint32_t *ext)
{
    uint32_t e = 0u;
    unsigned k, c;
    for (k = 0u; k < GX_N_OBJECT_VARS; ++k) {
        c = codes[k];
        if (c == GX_UNKNOWN) {
            c = gx_object_cards[k];
        } else if (c >= gx_object_cards[k]) {
            return GX_E_VALUE_OUT_OF_RANGE;
        }
        e += gx_object_ext_strides[k] * c;
    }
    *ext = e;
    return GX_OK;
}

int gx_action_index(const uint8_t codes[GX_N_ACTION_VARS], uint32_t *ext)
{
    uint32_t e = 0u;
    unsigned k, c;
    for (k = 0u; k < GX_N_ACTION_VARS; ++k) {
        c = codes[k];
        if (c == GX_UNKNOWN) {
            c = gx_action_cards[k];
        } else if (c >= gx_action_cards[k]) {
            return GX_E_VALUE_OUT_OF_RANGE;
        }
        e += gx_action_ext_strides[k] * c;
    }
    *ext = e;
    return GX_OK;
}

int gx_catalog_index(unsigned id, uint32_t *ext)
{
#if GX_N_CATALOG > 0
    if (id < GX_N_CATALOG) {
        *ext = gx_catalog_ext[id];
        return GX_OK;
    }
#else
    (void)id;
    (void)ext;
#endif
    return GX_E_UNKNOWN_OBJECT;
}

int gx_action_codes(unsigned action, uint8_t codes[GX_N_ACTION_VARS])
{
    unsigned k;
    if (action >= GX_N_ACTIONS) {
        return GX_E_VALUE_OUT_OF_RANGE;
    }
    for (k = GX_N_ACTION_VARS; k-- > 0u;) {   /* mixed radix, last variable fastest */
        codes[k] = (uint8_t)(action % gx_action_cards[k]);
        action /= gx_action_cards[k];
    }
    return GX_OK;
}

int gx_known_action_index(unsigned action, uint32_t *ext)
{
    uint8_t codes[GX_N_ACTION_VARS];
    int r = gx_action_codes(action, codes);
    return r == GX_OK ? gx_action_index(codes, ext) : r;
}

int gx_schema_matches(const uint8_t expected[32])
{
    unsigned k, diff = 0u;
    for (k = 0u; k < 32u; ++k) {
        diff |= (unsigned)(expected[k] ^ gx_schema_sha256[k]);
    }
    return diff == 0u;
}
"""
