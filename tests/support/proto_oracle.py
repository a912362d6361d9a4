"""An independent reading of PROTOCOL.md's request rules, for the codec and fuzz tests.

Written from the document, not from ``wire/``: byte positions are hard-coded here, so a
change to the codec's field table that the document does not describe makes tests fail.
"""

from __future__ import annotations

# error codes of PROTOCOL.md
UNKNOWN_MESSAGE, BAD_LENGTH, VALUE_OUT_OF_RANGE, UNKNOWN_NETWORK, NO_TABLE, UNKNOWN_OBJECT = 1, 2, 3, 4, 5, 6
REQUESTS = {0x00: "STABILITY_REQ", 0x01: "PDA_REQ", 0x02: "PEA_REQ", 0x03: "BEST_REQ",
            0x04: "INFO_REQ", 0x05: "ANNOUNCE"}


def nibble(data: bytes, i: int) -> int:
    """Code nibble i: byte 3 + i // 2, low nibble first."""
    return (data[3 + i // 2] >> (4 * (i % 2))) & 0xF


def expected(offset: int, data: bytes, *, obj_cards, act_cards, n_catalog: int,
             n_networks: int | None) -> tuple[str, int, int, int] | tuple[str]:
    """``("ok",)`` or ``("error", code, field index, value)`` for a request frame.

    ``n_networks`` None means no table is loaded. Precedence (PROTOCOL.md): unknown message,
    bad length, fields in frame order (catalog id, codes), no table, network.
    """
    if offset not in REQUESTS:
        return ("error", UNKNOWN_MESSAGE, 255, offset & 0xFF)
    if len(data) != 8:
        return ("error", BAD_LENGTH, 255, min(len(data), 255))
    if offset == 0x04:
        return ("ok",) if n_networks is not None else ("error", NO_TABLE, 255, 0)
    announce = offset == 0x05
    # field indices: STABILITY/PDA/PEA/BEST: seq 0, network 1, object 2, features 3..;
    # ANNOUNCE: seq 0, object 1, features 2..
    f_obj = 1 if announce else 2
    f0 = f_obj + 1
    n_obj = len(obj_cards)
    obj = data[2]
    if obj != 0xFF:
        if obj >= n_catalog:
            return ("error", UNKNOWN_OBJECT, f_obj, obj)
        for i in range(n_obj):
            if nibble(data, i) != 0xF:
                return ("error", VALUE_OUT_OF_RANGE, f0 + i, nibble(data, i))
    else:
        for i, card in enumerate(obj_cards):
            n = nibble(data, i)
            if n != 0xF and n >= card:
                return ("error", VALUE_OUT_OF_RANGE, f0 + i, n)
    if offset in (0x00, 0x05):
        for j, card in enumerate(act_cards):
            n = nibble(data, n_obj + j)
            if (n == 0xF and announce) or (n != 0xF and n >= card):
                return ("error", VALUE_OUT_OF_RANGE, f0 + n_obj + j, n)
    if announce:
        return ("ok",)
    if n_networks is None:
        return ("error", NO_TABLE, 255, 0)
    net = data[1]
    if net != 0xFF and net >= n_networks:
        return ("error", UNKNOWN_NETWORK, 1, net)
    return ("ok",)
