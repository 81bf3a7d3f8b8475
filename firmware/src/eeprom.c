/* Bit-banged I2C master and 24C256 access (see eeprom.h). At 11.0592 MHz one instruction takes 1.09 us,
 * longer than the 24C256's minimum SCL high (0.6 us) and, with the two or more instructions between
 * edges, its minimum SCL low (1.3 us) at 400 kHz: no delay loops are needed. */
#include "board.h"
#include "eeprom.h"
#include "eeprom_layout.h"
#include "proto.h"

__sbit __at(P3_BIT_ADDRESS(PIN_I2C_SCL_BIT)) I2C_SCL;
__sbit __at(P3_BIT_ADDRESS(PIN_I2C_SDA_BIT)) I2C_SDA;

#define DEVICE_WRITE (uint8_t)((EE_I2C_ADDRESS << 1) | I2C_WRITE_BIT)
#define DEVICE_READ (uint8_t)((EE_I2C_ADDRESS << 1) | I2C_READ_BIT)
#define PAGE_OFFSET_MASK (EE_PAGE_SIZE - 1)

static XDATA uint8_t page_copy[EE_PAGE_SIZE];

void i2c_release(void)
{
    I2C_SDA = 1;
    I2C_SCL = 1;
}

/* The bit-level I2C primitives in assembly (a third of the C size). SDA is sampled while SCL is high;
 * every SCL low phase spans at least two instructions (> 1.3 us). They use only A, B, C and DPTR, no R
 * register: callee_saves, their callers keep their R registers across the calls. */
#pragma callee_saves i2c_start,i2c_stop,i2c_write,i2c_read
static void i2c_start(void) __naked
{
    __asm
        setb _I2C_SDA
        setb _I2C_SCL
        clr  _I2C_SDA
        clr  _I2C_SCL
        ret
    __endasm;
}

static void i2c_stop(void) __naked
{
    __asm
        clr  _I2C_SDA
        setb _I2C_SCL
        setb _I2C_SDA
        ret
    __endasm;
}

/* byte in DPL, MSB first; returns 1 when the device acknowledged */
static uint8_t i2c_write(uint8_t b) __naked
{
    (void)b;
    __asm
        mov  a, dpl
        mov  b, #8
    00001$:
        rlc  a
        mov  _I2C_SDA, c
        setb _I2C_SCL
        clr  _I2C_SCL
        djnz 0xF0, 00001$        ; B counts the bits
        setb _I2C_SDA            ; release SDA for the acknowledge bit
        setb _I2C_SCL
        mov  c, _I2C_SDA         ; 0 = ACK
        clr  _I2C_SCL
        cpl  c
        clr  a
        rlc  a
        mov  dpl, a
        ret
    __endasm;
}

/* reads a byte; last (DPL) != 0 answers NAK (end of a sequential read), else ACK */
static uint8_t i2c_read(uint8_t last) __naked
{
    (void)last;
    __asm
        mov  dph, dpl            ; keep last
        setb _I2C_SDA
        mov  b, #8
    00001$:
        setb _I2C_SCL
        mov  c, _I2C_SDA
        rlc  a
        clr  _I2C_SCL
        djnz 0xF0, 00001$        ; B counts the bits
        mov  dpl, a
        mov  a, dph
        add  a, #0xFF            ; C = (last != 0)
        mov  _I2C_SDA, c
        setb _I2C_SCL
        clr  _I2C_SCL
        setb _I2C_SDA
        ret
    __endasm;
}

/* START, device address for writing and the 16-bit word address; 1 when all were acknowledged */
static uint8_t select_address(uint16_t addr)
{
    i2c_start();
    if (!i2c_write(DEVICE_WRITE)) {
        i2c_stop();
        return 0;
    }
    if (!i2c_write((uint8_t)(addr >> 8)) || !i2c_write((uint8_t)addr)) {
        i2c_stop();
        return 0;
    }
    return 1;
}

uint8_t ee_read_flags = EE_READ_STORE;

uint8_t ee_read(uint16_t addr, XDATA uint8_t *buf, uint16_t len)
{
    uint8_t b;
    if (!select_address(addr))
        return EE_FAIL;
    i2c_start(); /* repeated START */
    if (!i2c_write(DEVICE_READ)) {
        i2c_stop();
        return EE_FAIL;
    }
    while (len) {
        len--;
        b = i2c_read(len == 0);
        if (ee_read_flags & EE_READ_CRC)
            crc_feed(b);
        if (ee_read_flags & EE_READ_STORE)
            *buf++ = b;
    }
    i2c_stop();
    return EE_OK;
}

/* ACK polling: the 24C256 ignores its address until the internal write cycle has finished */
static uint8_t wait_write_cycle(void)
{
    uint16_t tries;
    for (tries = 0; tries < EE_ACK_POLL_LIMIT; tries++) {
        i2c_start();
        if (i2c_write(DEVICE_WRITE)) {
            i2c_stop();
            return EE_OK;
        }
        i2c_stop();
    }
    return EE_FAIL;
}

/* one page write (the range lies inside one page), skipped when the bytes are already there */
static uint8_t write_page(uint16_t addr, const XDATA uint8_t *buf, uint8_t len)
{
    uint8_t i;
    if (ee_read(addr, page_copy, len) != EE_OK)
        return EE_FAIL;
    for (i = 0; i < len; i++)
        if (page_copy[i] != buf[i])
            break;
    if (i == len)
        return EE_OK;
    if (!select_address(addr))
        return EE_FAIL;
    for (i = 0; i < len; i++) {
        if (!i2c_write(buf[i])) {
            i2c_stop();
            return EE_FAIL;
        }
    }
    i2c_stop();
    return wait_write_cycle();
}

uint8_t ee_write(uint16_t addr, const XDATA uint8_t *buf, uint16_t len)
{
    uint8_t chunk;
    while (len) {
        chunk = EE_PAGE_SIZE - ((uint8_t)addr & PAGE_OFFSET_MASK);
        if (chunk > len)
            chunk = (uint8_t)len;
        if (write_page(addr, buf, chunk) != EE_OK)
            return EE_FAIL;
        addr += chunk;
        buf += chunk;
        len -= chunk;
    }
    return EE_OK;
}
