"""Compliant handover controller with the ISO/TS 15066 safety layer."""
