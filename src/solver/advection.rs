//! Advection fields and their exact flow maps (seed paper, eqs. 12-14).
