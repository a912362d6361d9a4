"""The fixed C's answers per block kind: one typed accessor per kind (by extended index and
by codes), the misfit flag (with the intervals only), and the best actions (PDA's argmax,
PEA's action) with the tie rule (``gx_`` / ``GX_`` stand for the prefix).
"""

__all__ = ["BEST_ACTIONS", "KIND_WRAPPER_ACTION", "KIND_WRAPPER_OBJECT", "MISFIT_LOOKUPS"]

# The misfit flag (with the intervals only): network k's flagged entries are the sorted keys
# gx_misfit_keys[first[k] .. first[k] + count[k]), key = obj_ext * N_ACTION_POINTS + act_ext
# (FORMAT.md "Misfit"); a binary search, log2(flagged) + 1 comparisons, no recursion.
MISFIT_LOOKUPS = r"""
/* ---- misfit: this object's own trials with this action contradict the network ---------- */

static int gx_misfit_find(unsigned net, uint32_t obj_ext, uint32_t act_ext)
{
    gx_misfit_key key = (gx_misfit_key)obj_ext * GX_N_ACTION_POINTS + act_ext;
    uint32_t lo = gx_misfit_first[net], end = lo + gx_misfit_count[net], hi = end, mid;
    while (lo < hi) {
        mid = lo + (hi - lo) / 2u;
        if (gx_misfit_keys[mid] < key) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return lo < end && gx_misfit_keys[lo] == key;
}

int gx_misfit_ext(unsigned net, uint32_t obj_ext, uint32_t act_ext, uint8_t *out)
{
    const gx_block *b;
    uint32_t at;
    int r = gx_locate(net, GX_KIND_INTERVAL, obj_ext, act_ext, &b, &at);
    if (r != GX_OK) {
        return r;                 /* as gx_interval_ext: no intervals, no flags */
    }
    *out = (uint8_t)gx_misfit_find(net == GX_NET_DEFAULT ? GX_DEFAULT_NETWORK : net,
                                   obj_ext, act_ext);
    return GX_OK;
}

int gx_misfit(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS],
              const uint8_t act[GX_N_ACTION_VARS], uint8_t *out)
{
    uint32_t o, a;
    int r = gx_object_index(obj, &o);
    if (r == GX_OK) {
        r = gx_action_index(act, &a);
    }
    return r == GX_OK ? gx_misfit_ext(net, o, a, out) : r;
}
"""

# One typed accessor per block kind, by extended index and by codes ({kind}, {KIND}, {T}).
KIND_WRAPPER_ACTION = r"""
int gx_{kind}_ext(unsigned net, uint32_t obj_ext, uint32_t act_ext, {T} *out)
{
    const gx_block *b;
    uint32_t at;
    unsigned k;
    int r = gx_locate(net, GX_KIND_{KIND}, obj_ext, act_ext, &b, &at);
    if (r != GX_OK) {
        return r;
    }
    for (k = 0u; k < b->row_len; ++k) {
        out[k] = ({T})gx_value(b, at + k);
    }
    return GX_OK;
}

int gx_{kind}(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS],
           const uint8_t act[GX_N_ACTION_VARS], {T} *out)
{
    uint32_t o, a;
    int r = gx_object_index(obj, &o);
    if (r == GX_OK) {
        r = gx_action_index(act, &a);
    }
    return r == GX_OK ? gx_{kind}_ext(net, o, a, out) : r;
}
"""

KIND_WRAPPER_OBJECT = r"""
int gx_{kind}_ext(unsigned net, uint32_t obj_ext, {T} *out)
{
    const gx_block *b;
    uint32_t at;
    unsigned k;
    int r = gx_locate(net, GX_KIND_{KIND}, obj_ext, 0u, &b, &at);
    if (r != GX_OK) {
        return r;
    }
    for (k = 0u; k < b->row_len; ++k) {
        out[k] = ({T})gx_value(b, at + k);
    }
    return GX_OK;
}

int gx_{kind}(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS], {T} *out)
{
    uint32_t o;
    int r = gx_object_index(obj, &o);
    return r == GX_OK ? gx_{kind}_ext(net, o, out) : r;
}
"""

# --- best actions -------------------------------------------------------------------------------
BEST_ACTIONS = r"""
/* ---- best actions ------------------------------------------------------------------------ */

/* argmax of a row, lowest index on ties; tie = another action within one unit of the max
   (rounding to integers that sum to the scale splits an exact tie by one unit). */
static void gx_choose(const gx_block *b, uint32_t at, gx_choice *out)
{
    unsigned k, best = 0u, tie = 0u;
    uint32_t top = gx_value(b, at), v;
    for (k = 1u; k < b->row_len; ++k) {
        v = gx_value(b, at + k);
        if (v > top) {
            top = v;
            best = k;
        }
    }
    for (k = 0u; k < b->row_len; ++k) {
        v = gx_value(b, at + k);
        if (k != best && (v == top || v + 1u == top)) {
            tie = 1u;
        }
    }
    out->action = (uint8_t)best;
    out->tie = (uint8_t)tie;
    out->value = (uint16_t)top;
}

static int gx_choice_ext(unsigned kind, unsigned net, uint32_t obj_ext, gx_choice *out)
{
    const gx_block *b;
    uint32_t at;
    int r = gx_locate(net, kind, obj_ext, 0u, &b, &at);
    if (r == GX_OK) {
        gx_choose(b, at, out);
    }
    return r;
}

int gx_best_ext(unsigned net, uint32_t obj_ext, gx_choice *out)
{
    return gx_choice_ext(GX_KIND_PDA, net, obj_ext, out);
}

int gx_pea_best_ext(unsigned net, uint32_t obj_ext, gx_choice *out)
{
    return gx_choice_ext(GX_KIND_PEA, net, obj_ext, out);
}

int gx_best(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS], gx_choice *out)
{
    uint32_t o;
    int r = gx_object_index(obj, &o);
    return r == GX_OK ? gx_best_ext(net, o, out) : r;
}

int gx_pea_best(unsigned net, const uint8_t obj[GX_N_OBJECT_VARS], gx_choice *out)
{
    uint32_t o;
    int r = gx_object_index(obj, &o);
    return r == GX_OK ? gx_pea_best_ext(net, o, out) : r;
}
"""
