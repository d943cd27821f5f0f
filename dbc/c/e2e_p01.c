/* AUTOSAR E2E Profile 1 CRC for inpipe frames; parameters in e2e_p01.h. */
#include "e2e_p01.h"

#define E2E_P01_POLY 0x1Du
#define E2E_P01_INIT 0x00u

static uint8_t crc8_update(uint8_t crc, uint8_t byte)
{
    unsigned bit;

    crc = (uint8_t)(crc ^ byte);
    for (bit = 0u; bit < 8u; bit++) {
        if ((crc & 0x80u) != 0u) {
            crc = (uint8_t)((uint8_t)(crc << 1) ^ E2E_P01_POLY);
        } else {
            crc = (uint8_t)(crc << 1);
        }
    }
    return crc;
}

uint8_t inpipe_e2e_p01_crc(uint16_t data_id, const uint8_t *payload, size_t length)
{
    uint8_t crc = E2E_P01_INIT;
    size_t i;

    crc = crc8_update(crc, (uint8_t)(data_id & 0xFFu));
    crc = crc8_update(crc, (uint8_t)(data_id >> 8));
    for (i = 1u; i < length; i++) {
        crc = crc8_update(crc, payload[i]);
    }
    return crc;
}

void inpipe_e2e_p01_protect(uint16_t data_id, uint8_t *payload, size_t length)
{
    payload[0] = inpipe_e2e_p01_crc(data_id, payload, length);
}

bool inpipe_e2e_p01_check(uint16_t data_id, const uint8_t *payload, size_t length)
{
    return length >= 2u && payload[0] == inpipe_e2e_p01_crc(data_id, payload, length);
}
