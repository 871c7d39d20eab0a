# Beyond the paper: the MIL-STD-810H general minimum integrity random profile (7.7 g RMS)
# through the same mount, with the paper's coupling; a harsher, broader excitation.
base: paper-vibration
name: airborne
description: >
  paper-vibration driven by the MIL-STD-810H Method 514.8 Category 24 profile instead of the
  paper-like table profile (same mount and coupling).
vibration:
  profile: airborne
  rms_g: 0.0
