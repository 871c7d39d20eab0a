base: paper-vibration
name: ff-dynamic-path
description: >
  paper-vibration with a disturbance path that has dynamics of its own: the base
  acceleration reaches the mirror through the mount's rocking mode, a second-order path at
  35 Hz with the damping of an elastomer mount (0.3, unit DC gain), just above the 22 Hz
  isolation mode, so that in the band of the vibration a constant gain is wrong in
  magnitude (x1.4 at 22 Hz, x1.7 at 35 Hz) and phase (-32 deg at 22 Hz, -90 deg at 35 Hz):
  a feedforward must learn the path, not only the coupling.
plant:
  coupling_path_hz: 35.0   # the rocking mode of the mirror mount (above the 22 Hz isolator)
  coupling_path_zeta: 0.3  # elastomer: loss factor ~0.6
  disturbance_hold: linear
rules:
  coupling_path_hz: a mode just above the vibration band, where a gain is most wrong
  coupling_path_zeta: an elastomer mount's damping (loss factor ~0.6)
