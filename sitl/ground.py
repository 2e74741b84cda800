"""Flat ground at the home altitude (down = 0), applied as a constraint after each step.

A constraint rather than a spring: a vehicle resting on the ground is put back exactly
where it was each step, so it neither jitters nor drifts, and a stiff spring would
force a tiny time step. The vehicle is 'supported' when the step would push it into
the ground: the contact then absorbs the vertical speed (inelastic touchdown), settles roll and
pitch onto its landing gear within a few tens of ms (with the body rates of that motion,
which the gyro measures), and applies Coulomb friction
to the horizontal velocity. When the rotors push it upwards it lifts off by itself.

The contact is computed by sitl/physics_kernel.py (`contact`, compiled with the rigid body,
docs/speed.md §3), inside the steps it advances.
"""

from __future__ import annotations

GROUND_DOWN_M = 0.0  # the ground plane's down coordinate (physics_kernel.advance tests down >= 0)
