"""FMI.

Untrusted FMU archives checked and unpacked, and the FMU component (one FMI 2/3 instance, CS or ME).
"""
