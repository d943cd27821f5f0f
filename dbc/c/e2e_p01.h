/*
 * AUTOSAR E2E Profile 1 as inpipe uses it (see docs/e2e-profile1.md).
 *
 * Layout: byte 0 CRC, low nibble of byte 1 the alive counter (0..14).
 * CRC: CRC-8, polynomial 0x1D (x^8 + x^4 + x^3 + x^2 + 1), initial value 0x00, not
 * reflected, no final XOR, computed over the data ID's low byte, the data ID's high
 * byte (data ID mode BOTH), then payload bytes 1..length-1. The data ID of a message
 * is its E2E_DataID attribute in dbc/inpipe.dbc.
 */
#ifndef INPIPE_E2E_P01_H
#define INPIPE_E2E_P01_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* The Profile 1 CRC of payload[0..length-1] (byte 0, the CRC itself, is skipped). */
uint8_t inpipe_e2e_p01_crc(uint16_t data_id, const uint8_t *payload, size_t length);

/* Writes the CRC into payload[0]; the alive counter must already be in byte 1. */
void inpipe_e2e_p01_protect(uint16_t data_id, uint8_t *payload, size_t length);

/* True when payload[0] is the CRC of the rest (length >= 2). */
bool inpipe_e2e_p01_check(uint16_t data_id, const uint8_t *payload, size_t length);

#endif
