//! Physical model of the tendon-driven continuum manipulator rig and the virtual rig.
