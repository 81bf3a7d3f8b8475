"""The AT89C52's special function registers: one map of names, addresses and bits.

The core (SFR access kinds, reset values), the board (port latches) and the disassembler (names) all
read this module. Addresses are the direct addresses 0x80-0xFF; `sfr[]` arrays index them from 0x80.
"""

from __future__ import annotations

SFR_BASE = 0x80

SFR_NAMES = {
    0x80: "P0", 0x81: "SP", 0x82: "DPL", 0x83: "DPH", 0x87: "PCON", 0x88: "TCON", 0x89: "TMOD",
    0x8A: "TL0", 0x8B: "TL1", 0x8C: "TH0", 0x8D: "TH1", 0x90: "P1", 0x98: "SCON", 0x99: "SBUF",
    0xA0: "P2", 0xA8: "IE", 0xB0: "P3", 0xB8: "IP", 0xC8: "T2CON", 0xC9: "T2MOD", 0xCA: "RCAP2L",
    0xCB: "RCAP2H", 0xCC: "TL2", 0xCD: "TH2", 0xD0: "PSW", 0xE0: "ACC", 0xF0: "B",
}
SFR_ADDRESSES = {name: address for address, name in SFR_NAMES.items()}
BIT_NAMES = {
    0x88: "IT0", 0x89: "IE0", 0x8A: "IT1", 0x8B: "IE1", 0x8C: "TR0", 0x8D: "TF0", 0x8E: "TR1", 0x8F: "TF1",
    0x98: "RI", 0x99: "TI", 0x9A: "RB8", 0x9B: "TB8", 0x9C: "REN", 0x9D: "SM2", 0x9E: "SM1", 0x9F: "SM0",
    0xA8: "EX0", 0xA9: "ET0", 0xAA: "EX1", 0xAB: "ET1", 0xAC: "ES", 0xAD: "ET2", 0xAF: "EA",
    0xC8: "CP_RL2", 0xC9: "C_T2", 0xCA: "TR2", 0xCB: "EXEN2", 0xCC: "TCLK", 0xCD: "RCLK", 0xCE: "EXF2",
    0xCF: "TF2", 0xD0: "P", 0xD2: "OV", 0xD6: "AC", 0xD7: "CY",
}

P0, SP, DPL, DPH, PCON = 0x80, 0x81, 0x82, 0x83, 0x87
TCON, TMOD, TL0, TL1, TH0, TH1 = 0x88, 0x89, 0x8A, 0x8B, 0x8C, 0x8D
P1, SCON, SBUF, P2, IE, P3, IP = 0x90, 0x98, 0x99, 0xA0, 0xA8, 0xB0, 0xB8
T2CON, T2MOD, RCAP2L, RCAP2H, TL2, TH2 = 0xC8, 0xC9, 0xCA, 0xCB, 0xCC, 0xCD
PSW, ACC, B = 0xD0, 0xE0, 0xF0
PORT_ADDRESSES = (P0, P1, P2, P3)          # port n's latch
TIMER_ADDRESSES = (TCON, TMOD, TL0, TL1, TH0, TH1, T2CON, T2MOD, RCAP2L, RCAP2H, TL2, TH2)
assert all(SFR_ADDRESSES[name] == globals()[name] for name in SFR_ADDRESSES)

# Reset values that are not 0x00 (everything else resets to 0)
RESET_VALUES = {P0: 0xFF, P1: 0xFF, P2: 0xFF, P3: 0xFF, SP: 0x07}

# Bits
PSW_CY, PSW_AC, PSW_OV, PSW_P = 0x80, 0x40, 0x04, 0x01
PSW_BANK = 0x18
IE_EA, IE_ET2, IE_ES, IE_ET1, IE_EX1, IE_ET0, IE_EX0 = 0x80, 0x20, 0x10, 0x08, 0x04, 0x02, 0x01
TCON_TF1, TCON_TR1, TCON_TF0, TCON_TR0 = 0x80, 0x40, 0x20, 0x10
TCON_IE1, TCON_IT1, TCON_IE0, TCON_IT0 = 0x08, 0x04, 0x02, 0x01
T2_TF2, T2_EXF2, T2_RCLK, T2_TCLK, T2_EXEN2, T2_TR2, T2_CT2, T2_CPRL2 = 0x80, 0x40, 0x20, 0x10, 8, 4, 2, 1
SCON_REN, SCON_RB8, SCON_TI, SCON_RI = 0x10, 0x04, 0x02, 0x01
PCON_SMOD, PCON_PD, PCON_IDL = 0x80, 0x02, 0x01
P3_INT0, P3_INT1, P3_T0, P3_T1 = 0x04, 0x08, 0x10, 0x20
P1_T2, P1_T2EX = 0x01, 0x02

# sfr[] indices (address - 0x80), for the compiled code
I_ACC, I_B, I_PSW, I_SP, I_DPL, I_DPH = ACC - 0x80, B - 0x80, PSW - 0x80, SP - 0x80, DPL - 0x80, DPH - 0x80
I_P1, I_P2, I_P3 = P1 - 0x80, P2 - 0x80, P3 - 0x80
I_TCON, I_TMOD, I_TL0, I_TL1, I_TH0, I_TH1 = (a - 0x80 for a in (TCON, TMOD, TL0, TL1, TH0, TH1))
I_SCON, I_SBUF, I_IE, I_IP, I_PCON = (a - 0x80 for a in (SCON, SBUF, IE, IP, PCON))
I_T2CON, I_RCAP2L, I_RCAP2H, I_TL2, I_TH2 = (a - 0x80 for a in (T2CON, RCAP2L, RCAP2H, TL2, TH2))


def port_index(port: int) -> int:
    """sfr[] index of port n's latch."""
    return PORT_ADDRESSES[port] - SFR_BASE
