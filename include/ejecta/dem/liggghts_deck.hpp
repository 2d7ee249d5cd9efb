// LIGGGHTS 3.8 input decks equivalent to a dem::Scene (`ejecta simulate --export-liggghts DIR`).
//
// The deck, DIR/in.ejecta, is one file that runs unchanged with
//   mpirun -np N liggghts -in in.ejecta        (from inside DIR)
// and does what run_scene does, in LIGGGHTS' terms:
//   - atom types: 1 = bed grains, 2 = projectile grains (as in ejecta's dumps), 3 = the wall
//     material when it is neither of theirs; per-type Young's modulus and Poisson ratio, per-pair
//     restitution, friction, rolling friction = the smaller of the two (ejecta's mixing rule);
//   - `pair_style gran model hertz|hooke`, `tangential history` only with the friction effect
//     (`no_history` with zero friction otherwise: no tangential force), `rolling_friction cdt`
//     only with rolling (the same constant torque mu_r R* Fn as ejecta), gravity only with
//     gravity, the floor and four side walls (`fix wall/gran`) only with walls;
//   - the bed poured by `insert/pack` of the scene's grain count into the loose column ejecta
//     pours (a radius spread becomes `size_classes` equally likely discrete radii: LIGGGHTS 3.8
//     templates have constant radii only), settled for at most settle_time and stopped as ejecta
//     stops (fastest grain slower than settle_speed, checked every 1000 steps after 0.05 s), saved
//     to ejecta_bed.restart;
//   - the projectile (insert/pack of the clump's grains into a sphere of its radius, or one
//     sphere) `gap` above the highest bed grain within the projectile radius of the impact
//     point, `reset_timestep 0`, and a `dump custom` (id type x y z vx vy vz radius, sorted by id)
//     at each snapshot time: step = round(t / dt_impact), file dump.<step, 8 digits>.txt.
// Time steps: the ones ejecta's engine picks for the scene (System::start's rules, for the same
// radii and speeds), or the scene's given dt; the deck's header says which and why. They and the
// skins are `index` variables, so `-var dt_impact 5e-6` overrides one from the command line.
// Hooke's stiffness comes from characteristicVelocity = the scene's hooke_characteristic_speed,
// or (0) the phase's maximum speed, as in ejecta; LIGGGHTS applies it to each pair's own radii,
// ejecta to each material's mean radius (the same for monodisperse grains).
// Plain-text dumps only: Debian's LIGGGHTS cannot open gzipped dumps under mpirun (the scene's
// gzip is ignored; read_dump reads the dumps plain or gzipped afterwards).
// A bed deposited geometrically (method "deposit": no LIGGGHTS insertion does that) is poured and
// settled instead, said in the deck and in LiggghtsDeck::notes. Refused (InputError, one line):
// what LIGGGHTS cannot be given, a bed loaded from ejecta's own state file; and scenes ejecta
// itself refuses (tunnelling time step).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "ejecta/dem/scene.hpp"

namespace ejecta::dem {

inline constexpr const char* kLiggghtsDeckFile = "in.ejecta";
inline constexpr const char* kLiggghtsBedRestart = "ejecta_bed.restart";

struct LiggghtsDeckOptions {
  int size_classes = 5;  // discrete radii standing for a uniform radius spread (>= 2)
  // Steps between the settle checks (ejecta checks every 1000) and thermo lines.
  long settle_check_steps = 1000;
};

// A phase's time step as ejecta's engine would pick it, and why.
struct DeckTimeStep {
  double dt = 0.0;
  double skin = 0.0;       // ejecta's Verlet skin at that dt (LIGGGHTS `neighbor`)
  double max_speed = 0.0;  // the speed the step was chosen for (m/s)
  std::string limited_by;  // "contact", "rayleigh", "displacement" or "given"
  double steps_per_contact = 0.0;
};

struct LiggghtsDeck {
  std::string text;  // the whole deck (in.ejecta)
  bool has_bed = false;
  long bed_grains = 0;
  std::vector<double> bed_radii;        // the discrete radii inserted (one without a spread)
  double pour_top_z = 0.0;              // top of the insertion region (m)
  DeckTimeStep settle, impact;          // settle: only with a bed
  long settle_steps = 0;                // the most settle steps: round(settle_time / dt)
  long projectile_grains = 0;           // 0: no projectile
  std::vector<long> dump_steps;         // one per scene time, steps after release
  std::vector<std::string> dump_files;  // dump.<step>.txt
  // Where the deck does what ejecta does by other means (also "# NOTE:" lines in the deck).
  std::vector<std::string> notes;
};

// Throws InputError (one line naming the scene file) for what LIGGGHTS cannot express.
LiggghtsDeck liggghts_deck(const Scene& scene, const LiggghtsDeckOptions& options = {});

// Writes DIR/in.ejecta (created if needed; written to a temporary name and renamed) and returns
// its path; `notes` (optional) receives LiggghtsDeck::notes. Nothing is written when the scene
// is refused.
std::filesystem::path write_liggghts_deck(const Scene& scene, const std::filesystem::path& dir,
                                          const LiggghtsDeckOptions& options = {},
                                          std::vector<std::string>* notes = nullptr);

}  // namespace ejecta::dem
