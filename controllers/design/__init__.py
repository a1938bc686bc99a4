"""Designs: what a controller may know (DesignContext), cost and gain design, and the (R, Omega) design grid."""
