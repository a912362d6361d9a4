"""The fixed C's frame handler: ``gx_handle_frame``, one received classic CAN frame in, its
answer frames out (PROTOCOL.md), from the lookups, answers and frames before it (``gx_`` /
``GX_`` stand for the prefix).
"""

__all__ = ["HANDLER"]

# --- the frame handler -----------------------------------------------------------------------------
HANDLER = r"""
int gx_handle_frame(uint32_t id, const uint8_t data[8], uint8_t dlc, gx_frame out[],
                    unsigned n_out)
{
    const gx_block *b;
    gx_choice ch;
    uint32_t o = 0u, a = GX_N_ACTION_POINTS - 1u, at, support;
    unsigned off, k, c, f, seq, net, field0, flags = 0u;
    uint8_t codes[GX_N_ACTION_VARS];

    if (id < GX_BASE_ID || id > GX_BASE_ID + 0x0Fu) {
        return 0;                             /* not a request id: no answer */
    }
    if (out == 0 || n_out < GX_MAX_FRAMES || (data == 0 && dlc > 0u)) {
        return GX_E_ARGUMENT;
    }
    off = (unsigned)(id - GX_BASE_ID);
    seq = dlc > 0u ? data[0] : 0u;
    /* precedence: unknown message, bad length, the fields in frame order, network */
    if (off > GX_LAST_REQUEST || (off == GX_OFF_INTERVAL && !GX_HAS_INTERVAL)) {
        return gx_refuse(out, seq, GX_E_UNKNOWN_MESSAGE, off, 0xFFu, off);
    }
    if (dlc != 8u) {
        return gx_refuse(out, seq, GX_E_BAD_LENGTH, off, 0xFFu, dlc);
    }
    if (off == GX_OFF_INFO) {
        for (f = 0u; f < 2u; ++f) {
            gx_put(&out[f], GX_OFF_INFO + GX_OFF_RESPONSE, seq);
            for (k = 0u; k < 7u; ++k) {
                out[f].data[k + 1u] = gx_info_frames[f][k];
            }
        }
        return 2;
    }
#if GX_HAS_NEXT
    if (off == GX_OFF_NEXT_SET) {
        return gx_next_set(data, seq, out);
    }
#endif
    field0 = off == GX_OFF_ANNOUNCE ? 1u : 2u;   /* field index of the object byte */
    if (data[2] != 0xFFu) {                     /* a catalog id: every feature nibble 15 */
#if GX_N_CATALOG > 0
        if (data[2] >= GX_N_CATALOG) {
            return gx_refuse(out, seq, GX_E_UNKNOWN_OBJECT, off, field0, data[2]);
        }
        for (k = 0u; k < GX_N_OBJECT_VARS; ++k) {
            c = gx_nibble(data, k);
            if (c != GX_UNKNOWN) {
                return gx_refuse(out, seq, GX_E_VALUE_OUT_OF_RANGE, off, field0 + 1u + k, c);
            }
        }
        o = gx_catalog_ext[data[2]];
#else
        return gx_refuse(out, seq, GX_E_UNKNOWN_OBJECT, off, field0, data[2]);
#endif
    } else {
        for (k = 0u; k < GX_N_OBJECT_VARS; ++k) {
            c = gx_nibble(data, k);
            if (c == GX_UNKNOWN) {
                flags |= GX_F_MARGINAL;
                c = gx_object_cards[k];
            } else if (c >= gx_object_cards[k]) {
                return gx_refuse(out, seq, GX_E_VALUE_OUT_OF_RANGE, off, field0 + 1u + k, c);
            }
            o += gx_object_ext_strides[k] * c;
        }
    }
    if (off == GX_OFF_STABILITY || off == GX_OFF_ANNOUNCE || off == GX_OFF_INTERVAL) {
        a = 0u;
        for (k = 0u; k < GX_N_ACTION_VARS; ++k) {
            c = gx_nibble(data, GX_N_OBJECT_VARS + k);
            if (c == GX_UNKNOWN && off != GX_OFF_ANNOUNCE) {
                flags |= GX_F_MARGINAL;
                c = gx_action_cards[k];
            } else if (c >= gx_action_cards[k]) {
                return gx_refuse(out, seq, GX_E_VALUE_OUT_OF_RANGE, off,
                                 field0 + 1u + GX_N_OBJECT_VARS + k, c);
            }
            a += gx_action_ext_strides[k] * c;
        }
    }
#if GX_HAS_NEXT
    if (off == GX_OFF_NEXT && (data[7] >> 4) >= GX_NEXT_MODES) {   /* the mode nibble */
        return gx_refuse(out, seq, GX_E_VALUE_OUT_OF_RANGE, off, 3u + GX_N_OBJECT_VARS,
                         data[7] >> 4);
    }
#endif
    if (off == GX_OFF_ANNOUNCE) {               /* status: generation 0, no flags */
        gx_put(out, GX_OFF_ANNOUNCE + GX_OFF_RESPONSE, seq);
        return 1;
    }
    net = data[1];
    if (net == 0xFFu) {
        net = GX_DEFAULT_NETWORK;
        flags |= GX_F_DEFAULT_NETWORK;
    } else if (net >= GX_N_NETWORKS) {
        return gx_refuse(out, seq, GX_E_UNKNOWN_NETWORK, off, 1u, net);
    }
    /* NOVEL: no trial behind (object, action); the object queries ask "any action" */
    if (gx_locate(net, GX_KIND_SUPPORT, o, a, &b, &at) != GX_OK) {
        return gx_refuse(out, seq, GX_E_INTERNAL, off, 0xFFu, 0u);
    }
    support = gx_value(b, at);
    if (support == 0u) {
        flags |= GX_F_NOVEL;
    }
    switch (off) {
    case GX_OFF_STABILITY:
        if (gx_locate(net, GX_KIND_STABILITY, o, a, &b, &at) != GX_OK) {
            break;
        }
        gx_put(out, GX_OFF_STABILITY + GX_OFF_RESPONSE, seq)->data[1] = (uint8_t)flags;
#if GX_N_OUTCOMES <= 3
        for (k = 0u; k < GX_N_OUTCOMES; ++k) {
            gx_put16(&out->data[2u + 2u * k], gx_value(b, at + k));
        }
#else
        gx_row_u8(b, at, &out->data[2u]);
#endif
        return 1;
    case GX_OFF_PDA:
        if (gx_locate(net, GX_KIND_PDA, o, a, &b, &at) != GX_OK) {
            break;
        }
        gx_choose(b, at, &ch);
        if (ch.tie) {
            flags |= GX_F_TIE;
        }
        for (f = 0u; f < GX_PDA_FRAMES; ++f) {   /* flags bits 0-3, frame index bits 4-7 */
            gx_put(&out[f], GX_OFF_PDA + GX_OFF_RESPONSE, seq)->data[1] = (uint8_t)(flags | f << 4);
            for (k = 0u; k < 3u && 3u * f + k < GX_N_ACTIONS; ++k) {
                gx_put16(&out[f].data[2u + 2u * k], gx_value(b, at + 3u * f + k));
            }
        }
        return (int)GX_PDA_FRAMES;
    case GX_OFF_PEA:
    case GX_OFF_BEST:
        if (gx_choice_ext(off == GX_OFF_PEA ? GX_KIND_PEA : GX_KIND_PDA, net, o, &ch) != GX_OK
                || gx_action_codes(ch.action, codes) != GX_OK) {
            break;
        }
        gx_put(out, off + GX_OFF_RESPONSE, seq);
        out->data[1] = (uint8_t)(ch.tie ? flags | GX_F_TIE : flags);
        out->data[2] = ch.action;
        gx_put16(&out->data[3], ch.value);
        for (k = 0u; k < GX_N_ACTION_VARS; ++k) {   /* the action's codes from bit 40 */
            out->data[5u + (k >> 1)] |= (uint8_t)(codes[k] << ((k & 1u) * 4u));
        }
        return 1;
#if GX_HAS_NEXT
    case GX_OFF_NEXT:
        if (gx_locate(net, GX_KIND_NEXT, o, 0u, &b, &at) != GX_OK) {
            break;
        }
        return gx_next_answer(out, GX_OFF_NEXT, seq, flags, b, at, data[7] >> 4u, data[2]);
#endif
#if GX_HAS_INTERVAL
    case GX_OFF_INTERVAL:
        if (gx_locate(net, GX_KIND_INTERVAL, o, a, &b, &at) != GX_OK) {
            break;
        }
        if (gx_misfit_find(net, o, a)) {
            flags |= GX_F_MISFIT;
        }
        gx_put(out, GX_OFF_INTERVAL + GX_OFF_RESPONSE, seq)->data[1] = (uint8_t)flags;
        gx_put16(&out->data[2], gx_value(b, at));
        gx_put16(&out->data[4], gx_value(b, at + 1u));
        gx_put16(&out->data[6], support > 0xFFFFu ? 0xFFFFu : support);
        return 1;
#endif
    default:
        break;
    }
    return gx_refuse(out, seq, GX_E_INTERNAL, off, 0xFFu, 0u);
}
"""
