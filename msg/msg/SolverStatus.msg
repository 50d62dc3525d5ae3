# State of the otm_sim solver after the last tick, published on ~/status.
# Mirrors the solver's StepReport; cumulative counters count since the start (or the last reset).

std_msgs/Header header          # stamp: simulation time of the report; frame_id: the node's frame

float64 sim_time                # simulation time [s]
uint64 step                     # adaptive steps taken so far [1]
float64 dt                      # size of the last step [s]
float64 dt_limit_diffusive      # diffusive stability limit c h_min^2 / kappa [s] (inf when kappa = 0)
float64 dt_limit_advective      # advective Courant limit [s] (inf without advection)
float64 dt_limit_displacement   # limit from the allowed nodal displacement per step [s]
float64 dt_limit_wall           # concave-wall limit of the paper's eq. 48 [s] (inf without a concave wall or when kappa = 0)
string dt_limited_by            # the bound that set dt: none, interval, diffusive, displacement, advective, wall, rejection
uint32 substeps                 # substeps taken in the last tick [1]
float64 kappa                   # diffusivity [m^2/s]
uint64 node_count               # number of nodes [1]
uint64 point_count              # number of material points [1]
float64 total_mass              # M = sum m_p [kg]
float64 mass_injected           # mass injected since the start or the last reset [kg] (0: no sources exist yet)
float64 mass_removed            # mass removed since the start or the last reset [kg] (0: no outlets exist yet)
float64 mass_decayed            # mass decayed since the start or the last reset [kg] (decay_rate)
float64 mass_drift              # |M0 + injected - removed - decayed - M| / (M0 + injected) [1]
float64 mean_density            # M / sum v_p [kg/m^D]
float64 occupied_volume         # sum v_p [m^D]
float64 max_node_radius         # largest node distance from the container centre [m]
float64 second_moment           # sum m_p |x_p - c|^2 [kg m^2]
float64 min_det_f               # smallest det F_p of the last step [1]
uint32 newton_iterations_max    # most Newton iterations of a max-ent solve in the last step [1]
uint64 newton_fallbacks         # max-ent solves that fell back to the safeguarded method [1]
uint64 neighbourhood_growths    # neighbourhoods enlarged to keep the shape functions solvable [1]
uint32 failed_solves            # max-ent solves that failed in the last step before the fallback fixed them (many make a slow step) [1]
uint64 rebuilds                 # neighbour-list rebuilds [1]
uint64 rejected_steps           # steps rejected (det F <= 0) and redone smaller [1]
bool under_resolved             # a concave wall is under-resolved: spill_ratio above the limit (paper eq. 47)
float64 spill_ratio             # largest predicted spill depth at a concave wall in the last step / the MP's support spacing [1]
float64 spill_measured          # largest distance an MP was put back onto the wall in the last step / its support spacing [1]
uint64 nodes_projected          # node positions put back on the container wall [1]
uint64 points_projected         # material points put back on the container wall [1]
float64 step_wall_time          # wall-clock time of the last tick [s]
float64 real_time_factor        # achieved simulated time / wall-clock time over the last second [1]
float64 tick_rate               # achieved ticks per wall-clock second over the last second [Hz] (0 when paused or headless)
uint64 short_ticks              # ticks that advanced less simulated time than asked (solver behind) [1]
uint64 late_ticks               # ticks that overran their period (a solver step longer than it) [1]
bool paused                     # the simulation is paused
string accuracy                 # name of the accuracy preset in use
