/* Block copies, memset/memcmp-like loops and pointer arithmetic over external RAM, plus pdata. */
#include <stdint.h>
#include <string.h>
__xdata uint8_t src[512];
__xdata uint8_t dst[512];
__xdata __at(0x7F00) uint8_t top[256];
__pdata uint8_t page[32];
__xdata uint16_t sums[4];
void main(void)
{
    uint16_t i, sum = 0;
    for (i = 0; i < 512; i++) src[i] = (uint8_t)(i ^ (i >> 2));
    memcpy(dst, src, 512);
    for (i = 0; i < 256; i++) top[i] = dst[511 - i] + 1;
    for (i = 0; i < 32; i++) page[i] = top[i * 8];
    for (i = 0; i < 512; i++) sum += dst[i];
    sums[0] = sum;
    sums[1] = memcmp(src, dst, 512);
    memset(src, 0x5A, 100);
    sums[2] = src[99] + src[100];
    for (i = 0, sum = 0; i < 32; i++) sum = (sum << 1) ^ page[i];
    sums[3] = sum;
    while (1) ;
}
