/* CRC-16/CCITT and CRC-32 over a generated buffer, bitwise and table-driven. */
#include <stdint.h>
__xdata uint8_t buf[256];
__xdata uint16_t table16[256];
__xdata uint16_t crc16_results[4];
__xdata uint32_t crc32_result;
static uint16_t crc16_bitwise(const __xdata uint8_t *p, uint16_t n)
{
    uint16_t crc = 0xFFFF;
    uint8_t k;
    while (n--) {
        crc ^= (uint16_t)(*p++) << 8;
        for (k = 0; k < 8; k++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
    }
    return crc;
}
static uint32_t crc32(const __xdata uint8_t *p, uint16_t n)
{
    uint32_t crc = 0xFFFFFFFFul;
    uint8_t k;
    while (n--) {
        crc ^= *p++;
        for (k = 0; k < 8; k++) crc = (crc & 1) ? (crc >> 1) ^ 0xEDB88320ul : crc >> 1;
    }
    return ~crc;
}
void main(void)
{
    uint16_t i, crc;
    uint8_t k;
    for (i = 0; i < 256; i++) buf[i] = (uint8_t)(i * 7 + (i >> 3));
    for (i = 0; i < 256; i++) {
        crc = i << 8;
        for (k = 0; k < 8; k++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
        table16[i] = crc;
    }
    crc16_results[0] = crc16_bitwise(buf, 256);
    crc = 0xFFFF;
    for (i = 0; i < 256; i++) crc = (crc << 8) ^ table16[(uint8_t)(crc >> 8) ^ buf[i]];
    crc16_results[1] = crc;
    crc32_result = crc32(buf, 256);
    while (1) ;
}
