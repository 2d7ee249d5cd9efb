#include "ejecta/dem/liggghts_deck.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>
#include <sstream>

#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"

namespace ejecta::dem {

namespace {

[[noreturn]] void refuse(const Scene& sc, const std::string& what) {
  throw InputError(sc.path.string() + ": cannot export to LIGGGHTS: " + what);
}

std::string g(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

bool is_prime(long n) {
  if (n < 2) return false;
  for (long d = 2; d * d <= n; ++d)
    if (n % d == 0) return false;
  return true;
}

// LIGGGHTS wants its random seeds prime and above 10000.
long prime_at_least(long n) {
  while (!is_prime(n)) ++n;
  return n;
}

struct RadiusStats {
  long count = 0;
  double sum = 0.0, min = 1e300, max = 0.0;
  void add(double r, long n = 1) {
    count += n, sum += r * static_cast<double>(n);
    min = std::min(min, r), max = std::max(max, r);
  }
};

// The time step ejecta's engine picks for particles with these radii (per material) at
// `max_speed`: System::start on a few probe particles that reproduce each material's smallest,
// largest and mean radius (what derive_parameters reads), far enough apart not to touch.
DeckTimeStep probe_time_step(const Scene& sc, const std::vector<RadiusStats>& per_material,
                             double max_speed, const std::string& phase,
                             double steps_per_contact = 0.0) {
  SystemOptions o = sc.system;
  o.threads = 1;
  o.max_speed = max_speed;
  if (steps_per_contact > 0.0) o.steps_per_contact = steps_per_contact;  // the bed's own
  System s(o, sc.materials, sc.box);
  const double cx = 0.5 * (sc.box.lo.x + sc.box.hi.x), cy = 0.5 * (sc.box.lo.y + sc.box.hi.y);
  double z = sc.box.lo.z;
  auto add = [&](double r, int m) {
    z += 3.0 * r;
    s.add_particle({cx, cy, z}, {}, r, m, 1);
    z += 3.0 * r;
  };
  for (std::size_t m = 0; m < per_material.size(); ++m) {
    const RadiusStats& st = per_material[m];
    if (st.count == 0) continue;
    const int mi = static_cast<int>(m);
    if (st.count == 1 || st.max - st.min <= 1e-12 * st.max) {
      add(st.min, mi);
      continue;
    }
    const double mean = st.sum / static_cast<double>(st.count);
    add(st.min, mi);
    add(st.max, mi);
    add(std::clamp(3.0 * mean - st.min - st.max, st.min, st.max), mi);
  }
  const TimeStepReport rep = s.start();
  if (rep.refused) refuse(sc, phase + ": " + rep.warnings.back());
  return {rep.dt, rep.skin, max_speed, rep.limited_by, rep.steps_per_contact};
}

std::string why(const DeckTimeStep& t, const char* speed_what) {
  std::ostringstream os;
  if (t.limited_by == "given") {
    os << "the scene's [simulation].dt";
  } else {
    os << "ejecta's choice, limited by " << t.limited_by << " (";
    if (t.limited_by == "contact")
      os << g(t.steps_per_contact) << " steps per calibrated contact";
    else if (t.limited_by == "rayleigh")
      os << "a fraction of the Rayleigh time";
    else
      os << "no grain moves more than max_step_fraction of its radius per step";
    os << ") at " << speed_what << " " << g(t.max_speed) << " m/s";
  }
  return os.str();
}

// The per-type and per-pair material properties; ejecta's mixing rule for a pair is the
// smaller restitution, friction and rolling friction of the two.
struct Types {
  std::vector<int> material;  // per LIGGGHTS type (index 0 = type 1)
  int wall_type = 1;
};

Types atom_types(const Scene& sc) {
  Types t;
  t.material = {sc.bed.material, sc.projectile.material};
  const int w = sc.box.wall_material;
  if (w == t.material[0])
    t.wall_type = 1;
  else if (w == t.material[1])
    t.wall_type = 2;
  else
    t.material.push_back(w), t.wall_type = 3;
  return t;
}

std::string model_words(const Scene& sc) {
  std::string s = std::string("model ") + model_name(sc.system.model) + " tangential " +
                  (sc.system.effects.friction ? "history" : "no_history");
  if (sc.system.effects.rolling) s += " rolling_friction cdt";
  return s;
}

void setup_lines(std::ostream& os, const Scene& sc) {
  os << "atom_style      granular\n"
        "atom_modify     map array\n"
     << "boundary        " << (sc.system.effects.walls ? "f f m" : "m m m") << "\n"
     << "newton          off\n"
        "communicate     single vel yes\n"
        "units           si\n"
        "processors      * * 1\n";
}

void physics_lines(std::ostream& os, const Scene& sc, const Types& types, double vc,
                   const std::string& dt_var, const std::string& skin_var) {
  const int nt = static_cast<int>(types.material.size());
  auto per_type = [&](auto value) {
    std::string s;
    for (int m : types.material) s.append(" ").append(g(value(sc.materials[m])));
    return s;
  };
  auto per_pair = [&](auto value) {
    std::string s = " " + std::to_string(nt);
    for (int a : types.material)
      for (int b : types.material)
        s.append(" ").append(g(std::min(value(sc.materials[a]), value(sc.materials[b]))));
    return s;
  };
  const Effects& fx = sc.system.effects;
  os << "neighbor        ${" << skin_var << "} bin\n"
     << "neigh_modify    delay 0\n"
     << "fix m1 all property/global youngsModulus peratomtype"
     << per_type([](const Material& m) { return m.youngs_modulus; }) << "\n"
     << "fix m2 all property/global poissonsRatio peratomtype"
     << per_type([](const Material& m) { return m.poisson_ratio; }) << "\n"
     << "fix m3 all property/global coefficientRestitution peratomtypepair"
     << per_pair([](const Material& m) { return m.restitution; }) << "\n";
  if (fx.friction) {
    os << "fix m4 all property/global coefficientFriction peratomtypepair"
       << per_pair([](const Material& m) { return m.friction; }) << "\n";
  } else {
    os << "# no friction effect: no_history with zero friction, i.e. no tangential force\n"
       << "fix m4 all property/global coefficientFriction peratomtypepair"
       << per_pair([](const Material&) { return 0.0; }) << "\n";
  }
  if (fx.rolling)
    os << "fix m5 all property/global coefficientRollingFriction peratomtypepair"
       << per_pair([](const Material& m) { return m.rolling_friction; }) << "\n";
  if (sc.system.model == NormalModel::kHooke)
    os << "# Hooke: the spring that gives Hertz's peak overlap at this speed (ejecta's rule)\n"
       << "fix m6 all property/global characteristicVelocity scalar " << g(vc) << "\n";
  os << "pair_style      gran " << model_words(sc) << "\n"
     << "pair_coeff      * *\n"
     << "timestep        ${" << dt_var << "}\n";
  if (fx.gravity) {
    const Vec3 gv = sc.system.gravity;
    const double gn = std::sqrt(gv.x * gv.x + gv.y * gv.y + gv.z * gv.z);
    if (gn > 0)
      os << "fix gravi all gravity " << g(gn) << " vector " << g(gv.x / gn) << " " << g(gv.y / gn)
         << " " << g(gv.z / gn) << "\n";
  }
  if (fx.walls) {
    const Box& b = sc.box;
    const std::string w =
        "all wall/gran " + model_words(sc) + " primitive type " + std::to_string(types.wall_type);
    os << "fix wall_z0 " << w << " zplane " << g(b.lo.z) << "\n"
       << "fix wall_x0 " << w << " xplane " << g(b.lo.x) << "\n"
       << "fix wall_x1 " << w << " xplane " << g(b.hi.x) << "\n"
       << "fix wall_y0 " << w << " yplane " << g(b.lo.y) << "\n"
       << "fix wall_y1 " << w << " yplane " << g(b.hi.y) << "\n";
  }
  os << "fix integr all nve/sphere\n"
     << "variable speed atom sqrt(vx*vx+vy*vy+vz*vz)\n"
     << "compute vmax all reduce max v_speed\n"
     << "variable vmax equal c_vmax\n";
}

}  // namespace

LiggghtsDeck liggghts_deck(const Scene& sc, const LiggghtsDeckOptions& opt) {
  if (opt.size_classes < 2) refuse(sc, "size_classes must be >= 2");
  if (opt.settle_check_steps < 1) refuse(sc, "settle_check_steps must be >= 1");
  LiggghtsDeck d;
  const BedSpec& b = sc.bed;
  const ProjectileSpec& p = sc.projectile;
  const Box& box = sc.box;
  d.has_bed = b.count >= 0;
  if (d.has_bed && b.method == "file")
    refuse(sc,
           "[bed].method = \"file\" loads ejecta's own state format, which LIGGGHTS cannot "
           "read (pour the bed instead)");
  if (d.has_bed && b.method == "deposit") {
    d.notes.push_back(
        "[bed].method = \"deposit\" (geometric placement) has no LIGGGHTS insertion: the deck "
        "pours the same grains into ejecta's loose column and settles them instead (packing 0.594 "
        "poured vs 0.584 deposited, dem_bed_test)");
  } else if (d.has_bed && b.method != "pour") {
    refuse(sc, "[bed].method = \"" + b.method +
                   "\" has no LIGGGHTS equivalent here (only \"pour\" is exported)");
  }
  const Types types = atom_types(sc);
  const std::size_t nmat = sc.materials.size();
  const Vec3 gv = sc.system.gravity;
  const double gmag = std::sqrt(gv.x * gv.x + gv.y * gv.y + gv.z * gv.z);
  const double rg = p.grains == 1 ? p.radius : p.grain_radius;
  d.projectile_grains = p.enabled ? p.grains : 0;

  // The bed exactly as prepare_bed makes it (same count, radii, random loose column): the
  // settle time step depends on the column's top through the landing speed.
  std::vector<RadiusStats> bed_stats(nmat), impact_stats(nmat);
  double bed_rmax = 0.0;
  if (d.has_bed) {
    const double area = (box.hi.x - box.lo.x) * (box.hi.y - box.lo.y);
    const double vg = 4.0 / 3.0 * std::numbers::pi * std::pow(b.radius, 3);
    d.bed_grains =
        b.count > 0 ? b.count : std::max(1L, std::lround(b.settled_packing * area * b.height / vg));
    std::mt19937_64 rng(sc.seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::vector<double> radii(d.bed_grains);
    for (double& r : radii) r = b.radius * (1.0 + b.radius_spread * u(rng));
    const std::vector<Vec3> pos = random_loose_column(box, radii, b.pour_packing, sc.seed + 1);
    double htop = 0.0, top = box.lo.z;
    for (std::size_t i = 0; i < radii.size(); ++i) {
      htop = std::max(htop, pos[i].z - box.lo.z);
      top = std::max(top, pos[i].z + radii[i]);
      bed_stats[b.material].add(radii[i]);
      impact_stats[b.material].add(radii[i]);
      bed_rmax = std::max(bed_rmax, radii[i]);
    }
    d.pour_top_z = top;
    const double v_land = std::max(0.5, 1.5 * std::sqrt(2.0 * gmag * htop));
    d.settle = probe_time_step(sc, bed_stats, v_land, "[bed]", b.steps_per_contact);
    d.settle_steps = std::max(1L, std::lround(b.settle_time / d.settle.dt));
    if (b.radius_spread > 0.0) {
      const int k = opt.size_classes;
      for (int i = 0; i < k; ++i)
        d.bed_radii.push_back(b.radius * (1.0 + b.radius_spread * (2.0 * (i + 0.5) / k - 1.0)));
    } else {
      d.bed_radii.push_back(b.radius);
    }
  }
  if (p.enabled) impact_stats[p.material].add(rg, p.grains);
  const double vimp = p.enabled
                          ? std::sqrt(p.velocity.x * p.velocity.x + p.velocity.y * p.velocity.y +
                                      p.velocity.z * p.velocity.z)
                          : 0.0;
  d.impact = probe_time_step(sc, impact_stats, std::max(vimp, 0.5), "[projectile]");
  std::vector<double> times = sc.times_ms;
  if (times.empty()) times.push_back(0.0);
  for (double t : times) {
    const long step = std::lround(t * 1e-3 / d.impact.dt);
    d.dump_steps.push_back(step);
    char name[64];
    std::snprintf(name, sizeof name, "dump.%08ld.txt", step);
    d.dump_files.push_back(name);
  }
  const double vc_given = sc.system.hooke_characteristic_speed;
  const double vc_settle = vc_given > 0 ? vc_given : d.settle.max_speed;
  const double vc_impact = vc_given > 0 ? vc_given : d.impact.max_speed;
  // The box must hold the projectile when it is placed (LIGGGHTS inserts only inside it).
  const double z_proj_top =
      (d.has_bed ? std::max(d.pour_top_z, box.lo.z) + bed_rmax : box.lo.z) + p.gap + 2.0 * p.radius;
  const double z_box = std::max(box.hi.z, p.enabled ? z_proj_top + 2.0 * rg : 0.0);
  const long seed_base = 10007 + static_cast<long>(sc.seed % 100000) * 20;
  auto seed = [&](int k) { return prime_at_least(seed_base + 2000003L * k); };

  std::ostringstream os;
  std::string times_list, steps_list;
  for (std::size_t i = 0; i < times.size(); ++i) {
    times_list.append(i ? ", " : "").append(g(times[i]));
    steps_list.append(i ? ", " : "").append(std::to_string(d.dump_steps[i]));
  }
  const Effects& fx = sc.system.effects;
  std::string effects;
  for (auto [on, name] : {std::pair{fx.gravity, "gravity"},
                          {fx.friction, "friction"},
                          {fx.rolling, "rolling"},
                          {fx.walls, "walls"}})
    if (on) effects.append(effects.empty() ? "" : ", ").append(name);
  os << "# LIGGGHTS 3.8 input deck for the ejecta scene '" << sc.name << "' (" << sc.path.string()
     << "),\n# written by `ejecta simulate SCENE --export-liggghts DIR`. Run it from DIR:\n"
     << "#   mpirun -np N liggghts -in " << kLiggghtsDeckFile << "\n#\n"
     << "# It does what `ejecta simulate` does: model " << model_name(sc.system.model)
     << ", effects [" << effects << "] and nothing else;\n";
  if (d.has_bed)
    os << "# a bed of " << d.bed_grains << " grains poured at random and settled (at most "
       << g(b.settle_time) << " s; stops when the fastest grain is slower than "
       << g(b.settle_speed) << " m/s),\n# saved to " << kLiggghtsBedRestart << ";\n";
  if (p.enabled)
    os << "# a projectile of " << p.grains << (p.grains == 1 ? " sphere" : " grains in a sphere")
       << " of radius " << g(p.radius) << " m at (" << g(p.velocity.x) << ", " << g(p.velocity.y)
       << ", " << g(p.velocity.z) << ") m/s, released " << g(p.gap) << " m above the "
       << (d.has_bed ? "bed top" : "floor") << " at t = 0;\n";
  os << "# dumps (id type x y z vx vy vz radius, SI, sorted by id) at t = " << times_list
     << " ms after release,\n# steps " << steps_list << " (step = round(t / dt_impact)), files "
     << "dump.<step, 8 digits>.txt (plain text:\n# Debian's LIGGGHTS cannot write gzip under "
        "mpirun). Read them with `ejecta particles` (dt_s = dt_impact).\n#\n"
     << "# Time steps:\n";
  if (d.has_bed)
    os << "#   settle: dt_settle = " << g(d.settle.dt) << " s, "
       << why(d.settle, "the pour's landing speed") << "; skin " << g(d.settle.skin) << " m\n";
  os << "#   impact: dt_impact = " << g(d.impact.dt) << " s, "
     << why(d.impact, p.enabled ? "the impact speed" : "the scene's floor speed") << "; skin "
     << g(d.impact.skin) << " m\n";
  for (const std::string& note : d.notes) os << "# NOTE: " << note << "\n";
  if (sc.system.adaptive_dt && !(sc.system.dt > 0.0))
    os << "#   the scene's adaptive_dt is not exported (LIGGGHTS 3.8 has no adaptive step): "
          "ejecta starts\n#   the impact at dt_impact and lengthens it as the flow slows; this "
          "deck keeps dt_impact\n#   throughout (the same physics in more steps)\n";
  os << "# ejecta keeps its restitution within 1% at these steps (its dashpot is calibrated for "
        "the\n"
        "# clamped force and the first partial step of a contact is integrated exactly); "
        "LIGGGHTS'\n# textbook dashpot loses more at the same step (data/liggghts/README.md: "
        "6-11% at 25-53\n# steps per contact). LIGGGHTS keeps its default limitForce off: turning "
        "it on changes e.\n#\n"
     << "# Variables (override with -var NAME VALUE):\n"
        "#   "
     << (d.has_bed ? "dt_settle, dt_impact, skin_settle, skin_impact" : "dt_impact, skin_impact")
     << "  the values above\n";
  if (d.has_bed)
    os << "#   from_restart 1  skip the settle: read " << kLiggghtsBedRestart
       << " from an earlier run\n"
          "#   settle_only 1   stop once the settled bed is saved\n"
          "#   rest_steps N    benchmark: N steps of the settled bed at dt_impact first\n";
  os << "#   bench_steps N   benchmark: after release run N/4, then N steps, no dumps\n"
     << "# Ignored here (ejecta engine settings): threads, reorder_every, overlap_warning, "
        "gzip.\n\n";

  if (d.has_bed)
    os << "variable dt_settle index " << g(d.settle.dt) << "\n"
       << "variable skin_settle index " << g(d.settle.skin) << "\n"
       << "variable from_restart index 0\n"
          "variable settle_only index 0\n"
          "variable rest_steps index 0\n";
  os << "variable dt_impact index " << g(d.impact.dt) << "\n"
     << "variable skin_impact index " << g(d.impact.skin) << "\n"
     << "variable bench_steps index 0\n"
        "variable bench_warm equal floor(${bench_steps}/4)\n\n";

  const std::string domain = "region domain block " + g(box.lo.x) + " " + g(box.hi.x) + " " +
                             g(box.lo.y) + " " + g(box.hi.y) + " " + g(box.lo.z) + " " + g(z_box) +
                             " units box\n";
  const std::string ntypes = std::to_string(types.material.size());
  if (d.has_bed) {
    const long chunk = opt.settle_check_steps;
    os << "if \"${from_restart} == 1\" then \"jump SELF impact\"\n\n"
       << "# ---- bed: pour and settle -------------------------------------------------------\n";
    setup_lines(os, sc);
    os << domain << "create_box      " << ntypes << " domain\n";
    physics_lines(os, sc, types, vc_settle, "dt_settle", "skin_settle");
    const double rho = sc.materials[b.material].density;
    std::string dist;
    for (std::size_t i = 0; i < d.bed_radii.size(); ++i) {
      os << "fix bed_t" << i << " all particletemplate/sphere " << seed(1 + static_cast<int>(i))
         << " atom_type 1 density constant " << g(rho) << " radius constant " << g(d.bed_radii[i])
         << "\n";
      dist += " bed_t" + std::to_string(i) + " " + g(1.0 / static_cast<double>(d.bed_radii.size()));
    }
    os << "fix bed_d all particledistribution/discrete/numberbased " << seed(20) << " "
       << d.bed_radii.size() << dist << "\n"
       << "region pour block " << g(box.lo.x) << " " << g(box.hi.x) << " " << g(box.lo.y) << " "
       << g(box.hi.y) << " " << g(box.lo.z) << " " << g(d.pour_top_z) << " units box\n"
       << "fix pour all insert/pack seed " << seed(21)
       << " distributiontemplate bed_d maxattempt 1000 insert_every once overlapcheck yes all_in "
          "yes vel constant 0 0 0 particles_in_region "
       << d.bed_grains << " region pour\n"
       << "thermo_style    custom step atoms ke v_vmax cpu\n"
       << "thermo          " << chunk << "\n"
       << "thermo_modify   lost warn norm no\n"
       << "run             1\n"
       << "unfix           pour\n"
       << "# settle: at most round(settle_time / dt) steps; stop as ejecta does (checked every "
       << chunk << " steps\n# after 0.05 s): the fastest grain slower than settle_speed\n"
       << "variable nsettle equal round(" << g(b.settle_time) << "/${dt_settle})\n"
       << "variable nchunk equal floor((${nsettle}-1)/" << chunk << ")\n"
       << "variable kmin equal ceil(0.05/(" << chunk << "*${dt_settle}))\n"
       << "if \"${nchunk} < 1\" then \"jump SELF settle_rest\"\n"
       << "variable chunk loop ${nchunk}\n"
       << "label settle_loop\n"
       << "run             " << chunk << "\n"
       << "if \"${chunk} >= ${kmin} && ${vmax} < " << g(b.settle_speed)
       << "\" then \"jump SELF settled\"\n"
       << "next chunk\n"
       << "jump SELF settle_loop\n"
       << "label settle_rest\n"
       << "run             ${nsettle} upto\n"
       << "label settled\n"
       << "print \"ejecta: bed settled at step $(step), fastest grain ${vmax} m/s\"\n"
       << "write_restart   " << kLiggghtsBedRestart << "\n"
       << "if \"${settle_only} == 1\" then \"jump SELF done\"\n"
       << "clear\n\n"
       << "# ---- impact -----------------------------------------------------------------------\n"
       << "label impact\n";
    setup_lines(os, sc);
    os << "read_restart    " << kLiggghtsBedRestart << "\n";
  } else {
    os << "# ---- no bed: the projectile alone -----------------------------------------------\n";
    setup_lines(os, sc);
    os << domain << "create_box      " << ntypes << " domain\n";
  }
  physics_lines(os, sc, types, vc_impact, "dt_impact", "skin_impact");
  os << "thermo_style    custom step atoms ke v_vmax cpu\n"
     << "thermo          1000\n"
     << "thermo_modify   lost warn norm no\n";
  if (d.has_bed) os << "if \"${rest_steps} > 0\" then \"run ${rest_steps}\"\n";
  if (p.enabled) {
    // Bed top as ejecta measures it: the highest bed-grain centre within the projectile radius of
    // the impact point (the floor when there is none); the clump's centre `gap` above its surface.
    std::string zc;
    if (d.has_bed) {
      os << "variable in_cyl atom (type==1)*(((x-" << g(p.impact_x) << ")^2+(y-" << g(p.impact_y)
         << ")^2)<=" << g(p.radius * p.radius) << ")\n"
         << "variable z_in atom (z-" << g(box.lo.z) << ")*v_in_cyl\n"
         << "compute bed_top all reduce max v_z_in\n"
         << "thermo_style    custom step atoms ke v_vmax c_bed_top cpu\n"
         << "run             0\n"
         << "variable zc equal $(c_bed_top+" << g(box.lo.z + b.radius + p.gap + p.radius) << ")\n"
         << "print \"ejecta: bed top $(c_bed_top+" << g(box.lo.z)
         << ") m, projectile centre ${zc} m\"\n";
      zc = "${zc}";
    } else {
      zc = g(box.lo.z + p.gap + p.radius);
    }
    const double rho = sc.materials[p.material].density;
    if (p.grains == 1) {
      os << "create_atoms    2 single " << g(p.impact_x) << " " << g(p.impact_y) << " " << zc
         << " units box\n"
         << "set             type 2 diameter " << g(2.0 * p.radius) << "\n"
         << "set             type 2 density " << g(rho) << "\n"
         << "group           projectile type 2\n"
         << "velocity        projectile set " << g(p.velocity.x) << " " << g(p.velocity.y) << " "
         << g(p.velocity.z) << " units box\n";
    } else {
      os << "region clump sphere " << g(p.impact_x) << " " << g(p.impact_y) << " " << zc << " "
         << g(p.radius) << " units box\n"
         << "fix proj_t all particletemplate/sphere " << seed(30)
         << " atom_type 2 density constant " << g(rho) << " radius constant " << g(rg) << "\n"
         << "fix proj_d all particledistribution/discrete/numberbased " << seed(31)
         << " 1 proj_t 1.0\n"
         << "fix proj all insert/pack seed " << seed(32)
         << " distributiontemplate proj_d maxattempt 10000 insert_every once overlapcheck yes "
            "all_in yes vel constant "
         << g(p.velocity.x) << " " << g(p.velocity.y) << " " << g(p.velocity.z)
         << " particles_in_region " << p.grains << " region clump\n"
         << "run             1\n"
         << "unfix           proj\n"
         << "group           projectile type 2\n";
    }
  }
  os << "reset_timestep  0\n"
     << "if \"${bench_steps} > 0\" then \"run ${bench_warm}\" \"run ${bench_steps}\" \"jump SELF "
        "done\"\n\n"
     << "# ---- snapshots ---------------------------------------------------------------------\n";
  for (std::size_t i = 0; i < times.size(); ++i) {
    const std::string k = std::to_string(i + 1);
    const bool at_zero = d.dump_steps[i] == 0;
    os << "variable snap" << k << " equal round(" << g(times[i] * 1e-3) << "/${dt_impact})\n";
    if (!at_zero) os << "run             ${snap" << k << "} upto\n";
    os << "dump            snap" << k << " all custom " << (at_zero ? "1" : "${snap" + k + "}")
       << " dump.*.txt id type x y z vx vy vz radius\n"
       << "dump_modify     snap" << k
       << " pad 8 sort id format \"%d %d %.9g %.9g %.9g %.9g %.9g %.9g %.9g\"\n"
       << "run             0\n"
       << "undump          snap" << k << "\n";
  }
  os << "label done\n";
  d.text = os.str();
  return d;
}

std::filesystem::path write_liggghts_deck(const Scene& scene, const std::filesystem::path& dir,
                                          const LiggghtsDeckOptions& options,
                                          std::vector<std::string>* notes) {
  const LiggghtsDeck d = liggghts_deck(scene, options);
  if (notes) *notes = d.notes;
  std::filesystem::create_directories(dir);
  const std::filesystem::path file = dir / kLiggghtsDeckFile;
  write_file_atomic(file, d.text);
  return file;
}

}  // namespace ejecta::dem
