//! Containers (the domain Omega) and the Neumann condition by node projection (seed paper, Sec. 3).
