/* Bit-banged I2C master for the 24C256 on P3.4 (SCL) / P3.5 (SDA), commanded over the UART:
 *   'W' ah al n data[n] -> page write, then ACK polling; answers 'K', polls (NACKed address bytes) u16 LE
 *   'P' ah al n data[n] -> page write without polling; answers 'K' right after the STOP
 *   'B' ah al n data[n] -> address and data bytes but no STOP (power is cut by the test); answers 'K'
 *   'R' ah al n         -> random read then sequential read of n bytes; answers 'D' data[n]
 *   'C' n               -> current-address read of n bytes; answers 'D' data[n]
 * A NACK where an ACK was due answers 'N'. Boots by sending 'S'. */
#include "board_uart.h"

#define SCL P3_4
#define SDA P3_5
#define EE_WRITE 0xA0
#define EE_READ  0xA1
#define MAX_DATA 80

static __xdata unsigned char buf[MAX_DATA];

static void i2c_start(void)
{
    SDA = 1;
    SCL = 1;
    SDA = 0;
    SCL = 0;
}

static void i2c_stop(void)
{
    SDA = 0;
    SCL = 1;
    SDA = 1;
}

/* returns 1 when the slave acknowledged */
static __bit i2c_write(unsigned char b)
{
    unsigned char i;
    __bit ack;
    for (i = 0; i < 8; i++) {
        SDA = (b & 0x80) ? 1 : 0;
        SCL = 1;
        SCL = 0;
        b <<= 1;
    }
    SDA = 1;
    SCL = 1;
    ack = !SDA;
    SCL = 0;
    return ack;
}

static unsigned char i2c_read(__bit ack)
{
    unsigned char i, b = 0;
    SDA = 1;
    for (i = 0; i < 8; i++) {
        SCL = 1;
        b = (b << 1) | (SDA ? 1 : 0);
        SCL = 0;
    }
    SDA = ack ? 0 : 1;
    SCL = 1;
    SCL = 0;
    SDA = 1;
    return b;
}

static __bit send_address(unsigned char ah, unsigned char al)
{
    i2c_start();
    if (!i2c_write(EE_WRITE))
        return 0;
    return i2c_write(ah) && i2c_write(al);
}

static void read_into_uart(unsigned char n)
{
    unsigned char i;
    if (!i2c_write(EE_READ)) {
        i2c_stop();
        uart_put('N');
        return;
    }
    for (i = 0; i < n; i++)
        buf[i] = i2c_read(i + 1 < n);
    i2c_stop();
    uart_put('D');
    for (i = 0; i < n; i++)
        uart_put(buf[i]);
}

void main(void)
{
    unsigned char cmd, ah, al, n, i;
    unsigned int polls;
    uart_init();
    SCL = 1;
    SDA = 1;
    uart_put('S');
    for (;;) {
        cmd = uart_get();
        if (cmd == 'C') {
            n = uart_get();
            i2c_start();
            read_into_uart(n);
            continue;
        }
        ah = uart_get();
        al = uart_get();
        n = uart_get();
        if (cmd == 'R') {
            if (!send_address(ah, al)) {
                i2c_stop();
                uart_put('N');
                continue;
            }
            i2c_start();
            read_into_uart(n);
            continue;
        }
        for (i = 0; i < n; i++)
            buf[i] = uart_get();
        if (!send_address(ah, al)) {
            i2c_stop();
            uart_put('N');
            continue;
        }
        for (i = 0; i < n; i++)
            i2c_write(buf[i]);
        if (cmd == 'B') {
            uart_put('K');
            continue;
        }
        i2c_stop();
        polls = 0;
        if (cmd == 'W') {
            for (;;) {
                i2c_start();
                if (i2c_write(EE_WRITE))
                    break;
                polls++;
            }
            i2c_stop();
        }
        uart_put('K');
        uart_put(polls & 0xFF);
        uart_put(polls >> 8);
    }
}
