"""Control laws stepped once per period.

the balance law (LQR/LQI) and energy swing-up, one protocol.
"""
