"""E2E Profile 1: the shared test vectors (dbc/c/e2e_p01_vectors.txt, also checked by the
C routine in ``make c-test``) against autosar-e2e and against the documented parameters."""

from __future__ import annotations

from pathlib import Path

from e2e import p01

from dbc import E2EState
from tests.helpers import crc8, documented_crc

VECTORS = Path(__file__).resolve().parents[1] / "dbc" / "c" / "e2e_p01_vectors.txt"


def vectors() -> list[tuple[int, bytes, int]]:
    rows = []
    for line in VECTORS.read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            data_id, payload, crc = line.split()
            rows.append((int(data_id, 16), bytes.fromhex(payload), int(crc, 16)))
    return rows


def test_vectors_match_autosar_e2e_and_the_documented_parameters():
    rows = vectors()
    assert len(rows) >= 20
    for data_id, payload, crc in rows:
        assert payload[0] == crc
        assert documented_crc(data_id, payload) == crc
        assert p01.e2e_p01_check(bytearray(payload), data_id)
        zeroed = bytearray(payload)
        zeroed[0] = 0
        p01.e2e_p01_protect(zeroed, data_id, increment_counter=False)
        assert zeroed[0] == crc
        assert not p01.e2e_p01_check(bytearray([crc ^ 0x01, *payload[1:]]), data_id)


def test_not_the_sae_j1850_preset():
    """CRC-8/SAE-J1850 proper (init 0xFF, final XOR 0xFF) gives other CRCs."""
    assert crc8(b"123456789", 0x1D, 0xFF, 0xFF) == 0x4B  # the preset's check value
    differ = [crc != crc8(bytes([d & 0xFF, d >> 8]) + p[1:], 0x1D, 0xFF, 0xFF)
              for d, p, crc in vectors()]
    assert all(differ)


def test_every_dbc_data_id_has_a_vector_and_the_codec_agrees(codec):
    ids = {data_id for data_id, _, _ in vectors()}
    e2e = E2EState()
    for info in codec.messages:
        if info.e2e_data_id is None:
            continue
        assert info.e2e_data_id in ids, info.name
        values = {s: 0 for s in info.signals if s not in ("CRC", "AliveCounter")}
        msg = codec.message(info.name, values, e2e)
        assert msg.data[0] == documented_crc(info.e2e_data_id, bytes(msg.data)), info.name
