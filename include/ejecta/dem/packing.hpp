// Geometric bed preparation: a dense random packing built without dynamics, then relaxed briefly
// in the engine, instead of pouring a loose column and waiting for it to settle.
//
// deposit_bed() is sequential ballistic deposition with rolling (Visscher & Bolsterli 1972):
// each sphere is dropped at a random (x, y), falls straight down to its first touch, then rolls
// down over the spheres already placed (projected steepest descent with the non-overlap and
// wall constraints) until it rests on three supports, the floor or a wall. The rule gives a
// bulk packing fraction of ~0.58, the range of a poured bed; relax_bed() then lets gravity load
// the contacts (the deposit touches without force) until the bed is at rest. stress_profile()
// measures what the two beds are compared on (dem_bed_test): packing fraction, coordination
// number and the vertical stress (Love-Weber from the contact forces) against depth, next to
// the hydrostatic-like rho phi g depth.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "ejecta/dem/system.hpp"

namespace ejecta::dem {

struct DepositOptions {
  std::uint64_t seed = 1;
  double tolerance = 1e-6;    // of the radius: overlaps left after each placement at most this
  int max_iterations = 2000;  // descent steps per sphere (a sphere that has not come to rest
                              // by then stays where it is, touching what it touched)
};

struct Deposit {
  std::vector<Vec3> positions;  // in the order of the radii given
  double top = 0.0;             // highest centre
  long unrested = 0;            // spheres that hit max_iterations
  double worst_overlap = 0.0;   // largest overlap left / smaller radius
};

// Spheres of the given radii deposited into the box (floor at lo.z, side walls at lo/hi x, y).
// Throws InputError when the box is narrower than a sphere.
Deposit deposit_bed(const Box& box, const std::vector<double>& radii, const DepositOptions& o);

// A deposit touches without force: under gravity it then settles until its contacts carry the
// overburden, which is most of relax_bed()'s time in a deep bed (54 ms of simulated time for
// paper_full's 7 cm). precompress_deposit() moves every grain down by that settlement first.
// The elastic part from the Hertz law in mean field: at depth d the vertical stress rho phi g d
// is carried by `coordination` contacts per grain, isotropically oriented and closed by the
// affine strain eps, which gives eps(d) = (8 pi R^2 rho g d / (Z K))^(2/3) / (2 R) with
// K = 4/3 E* sqrt(R / 2) (phi cancels); a grain at height z above the floor moves down by
// u(z) = scale * integral of eps from the floor to z. The deposit settles more than that (its
// grains also rearrange): on a 5 x 5 cm cut of paper_full's bed (README, DEM; three seeds) the
// default 1.5 brings it to rest in 6-8 ms instead of 54, at 0.86-0.96 of rho phi g d by depth
// quarter against 0.56-0.73 without (the rest is on the side walls' friction); paper_full's
// whole bed in 10 ms at 0.91-0.93.
struct PrecompressOptions {
  double scale = 1.5;         // settlement in units of the mean-field elastic one (0: none)
  double coordination = 5.4;  // load-bearing contacts per grain (a relaxed deposit's)
  double gravity = 9.81;      // m/s^2
};

// Returns the settlement given to the highest grain (m). radius is the grains' mean radius.
double precompress_deposit(std::vector<Vec3>& positions, const Box& box, double radius,
                           const Material& material, const PrecompressOptions& o);

struct RelaxOptions {
  double max_time = 0.1;       // s of simulated time at most
  double settle_speed = 0.01;  // m/s: relaxed when the fastest grain is slower
  double min_time = 0.005;     // s: at least (the contacts load within a few contact times)
  // Kinetic energy quenching: every quench_every seconds, for quench_time seconds at most, all
  // velocities are set to zero, which takes the deposit to a static equilibrium without
  // waiting for its rattlers to roll to rest. Relaxed when, quench_every after a quench, the
  // fastest grain is still slower than settle_speed (nothing started moving again) and the
  // rms speed below rest_rms_fraction of it (the bed is not creeping into its load); if that
  // has not happened by quench_time the run goes on freely under the same criterion.
  double quench_every = 0.002;
  double quench_time = 0.05;
  double rest_rms_fraction = 0.1;  // ... and the rms speed below this fraction of settle_speed
  double free_time = 0.0;          // s of free run after the quenched rest (0: none)
  // Called after each check: simulated time so far, max_time, steps so far, particle-steps per
  // second.
  std::function<void(double, double, long, double)> on_progress{};
};

struct RelaxReport {
  double simulated_s = 0.0;
  long steps = 0;
  double wall_s = 0.0;
  double max_speed = 0.0;  // at the end
  bool settled = false;
};

// Runs a started System under its own effects until it is at rest (or max_time).
RelaxReport relax_bed(System& s, const RelaxOptions& o);

struct StressBin {
  double depth = 0.0;         // of the bin centre below the surface (m)
  long grains = 0;            // grain centres in the bin (inset from the walls)
  double coordination = 0.0;  // mean number of touching neighbours (grains and walls)
  double sigma_zz = 0.0;      // vertical stress, Pa: (1/V) sum over contacts in the bin of
                              // f_n n_z^2 |branch| (contact points inside the bin)
  double mean_force = 0.0;    // mean normal contact force of the bin's contacts (N)
  double hydrostatic = 0.0;   // rho phi g depth with phi the bed's bulk packing (Pa)
};

struct StressProfile {
  double surface = 0.0;       // bed surface height: mean of the highest grain centres + R
  double bulk_packing = 0.0;  // packing fraction from floor_gap to 2 diameters below the surface
  double coordination = 0.0;  // mean over those grains (inset from the walls)
  std::vector<StressBin> bins;
};

// The profile over `bins` layers from the surface down to `floor_gap` above the floor, grains
// within `inset` of a side wall left out. gravity is the magnitude used for `hydrostatic`.
StressProfile stress_profile(const System& s, int bins, double inset, double floor_gap,
                             double gravity);

}  // namespace ejecta::dem
