// Reading a DEM scene TOML (docs/scene-toml.md): its schema and the typed reads of each table,
// through the one configuration reader (config.hpp).
#include "ejecta/dem/scene.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <iterator>
#include <numbers>
#include <string>
#include <string_view>
#include <vector>

#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/text.hpp"

namespace ejecta::dem {

namespace {

using config::Range;

const config::Schema& scene_schema() {
  static const config::Schema schema = {
      {"", {"name"}},
      {"[simulation]",
       {"model",
        "effects",
        "steps_per_contact",
        "threads",
        "seed",
        "skin",
        "reorder_every",
        "overlap_warning",
        "dt",
        "max_step_fraction",
        "hooke_characteristic_speed",
        "sleep_speed",
        "sleep_steps",
        "adaptive_dt",
        "adapt_every",
        "adapt_margin",
        "adapt_growth",
        "adapt_min_speed",
        "skin_steps",
        "skin_cap"}},
      {"[[materials]]",
       {"name", "density", "youngs_modulus", "poisson_ratio", "restitution", "friction",
        "rolling_friction", "cohesion_energy_density"}},
      {"[box]", {"size", "wall_material"}},
      {"[bed]",
       {"material", "radius", "radius_spread", "height", "count", "method", "file", "save",
        "pour_packing", "settle_time", "settle_speed", "settled_packing", "precompress",
        "steps_per_contact"}},
      {"[projectile]",
       {"material", "radius", "grain_radius", "grains", "velocity", "impact_point", "gap"}},
      {"[output]", {"times_ms", "gzip"}},
      {"[kinematic]",
       {"crater_diameter", "inner_radius", "speed_coefficient", "mu", "angle_deg",
        "time_coefficient", "time_exponent", "number_exponent", "fluctuation_ratio",
        "correlated_fraction", "correlation_length", "grains", "grain_radius", "material",
        "surface_height", "collisions", "batch_s", "cluster_angle", "cluster_grains"}},
  };
  return schema;
}

constexpr config::Name<NormalModel> kModelNames[] = {{"hertz", NormalModel::kHertz},
                                                     {"hooke", NormalModel::kHooke}};

// [simulation] effects: each name turns one on.
constexpr config::Name<bool Effects::*> kEffectNames[] = {{"gravity", &Effects::gravity},
                                                          {"friction", &Effects::friction},
                                                          {"rolling", &Effects::rolling},
                                                          {"walls", &Effects::walls},
                                                          {"cohesion", &Effects::cohesion}};

// The index of the material that key `key` of `t` names (default: the first material).
int material_index(const config::Table& t, std::string_view key,
                   const std::vector<Material>& materials) {
  const std::string name = t.string_or(key, materials.front().name);
  for (std::size_t i = 0; i < materials.size(); ++i)
    if (materials[i].name == name) return static_cast<int>(i);
  t.fail(key, "'" + name + "' is not among [[materials]]");
}

std::vector<Material> read_materials(const std::vector<config::Table>& tables) {
  std::vector<Material> materials;
  for (const config::Table& t : tables) {
    Material m;
    m.name = t.string_or("name", "material" + std::to_string(materials.size()));
    m.density = t.number_or("density", m.density, {}, "kg/m^3");
    m.youngs_modulus = t.number_or("youngs_modulus", m.youngs_modulus, {}, "Pa");
    m.poisson_ratio = t.number_or("poisson_ratio", m.poisson_ratio);
    m.restitution = t.number_or("restitution", m.restitution);
    m.friction = t.number_or("friction", m.friction);
    m.rolling_friction = t.number_or("rolling_friction", m.rolling_friction);
    m.cohesion_energy_density =
        t.number_or("cohesion_energy_density", m.cohesion_energy_density, {}, "J/m^3");
    const std::string err = validate(m);
    if (!err.empty()) t.fail_table("material '" + m.name + "': " + err);
    for (const Material& other : materials)
      if (other.name == m.name) t.fail_table("material '" + m.name + "' defined twice");
    materials.push_back(m);
  }
  if (materials.empty()) materials.push_back(Material{});
  return materials;
}

void read_simulation(const config::Table& t, Scene& sc) {
  SystemOptions& o = sc.system;
  o.model = t.choice_or("model", o.model, kModelNames);
  if (auto names = t.strings("effects")) {
    for (const std::string& name : *names) {
      auto it = std::find_if(std::begin(kEffectNames), std::end(kEffectNames),
                             [&](const auto& e) { return e.name == name; });
      if (it == std::end(kEffectNames)) t.fail("effects", "unknown effect \"" + name + "\"");
      o.effects.*(it->value) = true;
    }
    if (o.effects.rolling && !o.effects.friction)
      t.fail("effects", "\"rolling\" needs \"friction\"");
  }
  // Counts are read as numbers (an integer or a float with whole value) and truncated.
  o.steps_per_contact = t.number_or("steps_per_contact", o.steps_per_contact, Range::at_least(5));
  o.threads = static_cast<int>(t.number_or("threads", o.threads));
  sc.seed = static_cast<std::uint64_t>(t.number_or("seed", static_cast<double>(sc.seed)));
  o.skin = t.number_or("skin", o.skin, {}, "m");
  o.skin_steps = t.number_or("skin_steps", o.skin_steps, Range::non_negative());
  o.skin_cap = t.number_or("skin_cap", o.skin_cap, Range::at_least(1));
  o.dt = t.number_or("dt", o.dt, {}, "s");
  o.reorder_every = static_cast<int>(t.number_or("reorder_every", o.reorder_every));
  o.overlap_warning = t.number_or("overlap_warning", o.overlap_warning);
  o.max_step_fraction = t.number_or("max_step_fraction", o.max_step_fraction);
  o.hooke_characteristic_speed =
      t.number_or("hooke_characteristic_speed", o.hooke_characteristic_speed, {}, "m/s");
  o.sleep_speed = t.number_or("sleep_speed", o.sleep_speed, Range::non_negative(), "m/s");
  o.sleep_steps = static_cast<int>(t.number_or("sleep_steps", o.sleep_steps, Range::at_least(1)));
  o.adaptive_dt = t.boolean_or("adaptive_dt", o.adaptive_dt);
  o.adapt_every = static_cast<int>(t.number_or("adapt_every", o.adapt_every, Range::at_least(1)));
  o.adapt_margin = t.number_or("adapt_margin", o.adapt_margin, Range::at_least(1));
  o.adapt_growth = t.number_or("adapt_growth", o.adapt_growth, Range::closed(1, 2));
  o.adapt_min_speed = t.number_or("adapt_min_speed", o.adapt_min_speed, Range::positive(), "m/s");
}

void read_box(const config::Table& t, const std::vector<Material>& materials, Scene& sc) {
  if (auto size = t.numbers("size", 3, Range::positive(), "m")) {
    sc.box.lo = {-(*size)[0] / 2, -(*size)[1] / 2, 0.0};
    sc.box.hi = {(*size)[0] / 2, (*size)[1] / 2, (*size)[2]};
  }
  if (t.has("wall_material")) sc.box.wall_material = material_index(t, "wall_material", materials);
}

void read_bed(const config::Table& t, const std::vector<Material>& materials,
              const std::filesystem::path& folder, Scene& sc) {
  BedSpec& b = sc.bed;
  b.material = material_index(t, "material", materials);
  b.radius = t.number_or("radius", b.radius, Range::positive(), "m");
  b.radius_spread = t.number_or("radius_spread", 0.0, Range::closed_open(0.0, 0.5));
  b.height = t.number_or("height", b.height, Range::positive(), "m");
  b.count = static_cast<long>(t.number_or("count", 0));
  b.method = t.string_or("method", "pour");
  if (b.method != "pour" && b.method != "deposit" && b.method != "file")
    t.fail("method", "expected one of \"pour\", \"deposit\", \"file\", got \"" + b.method + "\"");
  if (b.method == "file") {
    const std::string f = t.string_or("file", "");
    if (f.empty()) t.missing("file", "required with method = \"file\"");
    b.file = folder / f;
  }
  if (auto save = t.string("save")) b.save = folder / *save;
  b.pour_packing = t.number_or("pour_packing", b.pour_packing, Range::open_closed(0.0, 0.35));
  b.settled_packing = t.number_or("settled_packing", b.settled_packing);
  b.settle_time = t.number_or("settle_time", b.settle_time, Range::positive(), "s");
  b.settle_speed = t.number_or("settle_speed", b.settle_speed, Range::positive(), "m/s");
  b.precompress = t.number_or("precompress", b.precompress, Range::closed(0.0, 5.0));
  b.steps_per_contact = t.number_or("steps_per_contact", b.steps_per_contact);
  if (!(b.steps_per_contact == 0.0 || b.steps_per_contact >= 5.0))
    t.fail("steps_per_contact", "must be 0 (the [simulation] value) or at least 5, got " +
                                    format_number(b.steps_per_contact));
  if (!sc.system.effects.gravity && (b.method == "pour" || b.method == "deposit"))
    t.fail("method", "\"" + b.method + "\" needs the \"gravity\" effect");
}

void read_projectile(const config::Table& t, const std::vector<Material>& materials, Scene& sc) {
  ProjectileSpec& p = sc.projectile;
  p.material = material_index(t, "material", materials);
  p.radius = t.number_or("radius", p.radius, Range::positive(), "m");
  p.grain_radius = t.number_or("grain_radius", p.grain_radius, Range::positive(), "m");
  p.grains =
      static_cast<long>(t.number_or("grains", static_cast<double>(p.grains), Range::at_least(1)));
  if (p.grains > 1 && p.grain_radius >= p.radius)
    t.fail("grain_radius", "must be smaller than radius");
  if (auto v = t.array<3>("velocity", "m/s")) p.velocity = {(*v)[0], (*v)[1], (*v)[2]};
  if (auto ip = t.array<2>("impact_point", "m")) p.impact_x = (*ip)[0], p.impact_y = (*ip)[1];
  p.gap = t.number_or("gap", p.gap, Range::non_negative(), "m");
}

void read_output(const config::Table& t, Scene& sc) {
  if (auto times = t.numbers("times_ms", 0, Range::non_negative(), "ms")) sc.times_ms = *times;
  std::sort(sc.times_ms.begin(), sc.times_ms.end());
  sc.gzip = t.boolean_or("gzip", sc.gzip);
}

// [kinematic]: the launch law and the ejecta (kinematic.hpp).
void read_kinematic(const config::Table& t, const std::vector<Material>& materials, Scene& sc) {
  KinematicSpec& k = sc.kinematic;
  LaunchLaw& law = k.law;
  k.enabled = true;
  law.crater_radius =
      0.5 * t.number_or("crater_diameter", 2.0 * law.crater_radius, Range::positive(), "m");
  law.inner_radius = t.number_or("inner_radius", law.inner_radius, {}, "m");
  if (!(law.inner_radius > 0.0 && law.inner_radius < law.crater_radius))
    t.fail("inner_radius",
           "must lie in (0, crater_diameter / 2), got " + format_number(law.inner_radius));
  law.speed_coefficient =
      t.number_or("speed_coefficient", law.speed_coefficient, Range::positive());
  law.mu = t.number_or("mu", law.mu, Range::positive());
  law.angle_deg = t.number_or("angle_deg", law.angle_deg, Range::open(0.0, 90.0), "deg");
  law.time_coefficient =
      t.number_or("time_coefficient", law.time_coefficient, Range::non_negative(), "s");
  law.time_exponent = t.number_or("time_exponent", law.time_exponent);
  law.number_exponent = t.number_or("number_exponent", law.number_exponent, Range::positive());
  k.fluctuation_ratio = t.number_or("fluctuation_ratio", k.fluctuation_ratio, Range::closed(0, 1));
  k.correlated_fraction =
      t.number_or("correlated_fraction", k.correlated_fraction, Range::closed(0, 1));
  k.correlation_length = t.number_or("correlation_length", k.correlation_length, {}, "m");
  if (!(k.correlation_length >= 0.0 && k.correlation_length < law.crater_radius))
    t.fail("correlation_length",
           "must lie in [0, crater_diameter / 2), got " + format_number(k.correlation_length));
  k.grains =
      std::lround(t.number_or("grains", static_cast<double>(k.grains), Range::closed(1.0, 2e7)));
  k.grain_radius = t.number_or("grain_radius", k.grain_radius, Range::positive(), "m");
  k.material = material_index(t, "material", materials);
  k.surface_z =
      sc.box.lo.z + t.number_or("surface_height", sc.bed.height, Range::non_negative(), "m");
  k.collisions = t.boolean_or("collisions", k.collisions);
  k.batch_s = t.number_or("batch_s", k.batch_s, Range::positive(), "s");
  // Clusters: both keys or neither (kinematic.hpp).
  const bool has_angle = t.has("cluster_angle"), has_grains = t.has("cluster_grains");
  if (has_angle != has_grains)
    t.fail(has_angle ? "cluster_angle" : "cluster_grains",
           has_angle ? "needs cluster_grains" : "needs cluster_angle");
  if (has_angle) {
    k.cluster_angle = *t.number("cluster_angle", {}, "rad");
    if (!(k.cluster_angle > 0.0 && k.cluster_angle <= std::numbers::pi))
      t.fail("cluster_angle", "must be in (0, pi] (rad), got " + format_number(k.cluster_angle));
    k.cluster_grains = *t.number("cluster_grains", Range::closed(1.0, 1e5));
  }
  if (!(sc.system.gravity.z < 0.0)) t.fail_table("needs gravity pointing down");
}

}  // namespace

std::vector<std::string> scene_keys() {
  return scene_schema().keys();
}

Scene parse_scene(const std::string& src, const std::filesystem::path& file) {
  const config::Document doc(src, file.string(), scene_schema());
  const config::Table top = doc.root();
  Scene sc;
  sc.path = file;
  sc.name = top.string_or("name", file.stem().string());
  // Materials first: other tables refer to them by name.
  sc.materials = read_materials(top.tables("materials"));
  const std::vector<Material>& materials = sc.materials;
  read_simulation(top.table("simulation"), sc);
  read_box(top.table("box"), materials, sc);
  if (const config::Table bed = top.table("bed"); bed.present())
    read_bed(bed, materials, file.parent_path(), sc);
  else
    sc.bed.count = -1;  // no bed
  if (const config::Table projectile = top.table("projectile"); projectile.present())
    read_projectile(projectile, materials, sc);
  else
    sc.projectile.enabled = false;
  read_output(top.table("output"), sc);
  if (const config::Table kinematic = top.table("kinematic"); kinematic.present()) {
    read_kinematic(kinematic, materials, sc);
    return sc;
  }
  if (sc.bed.count < 0 && !sc.projectile.enabled)
    top.fail_table("the scene has neither bed nor projectile");
  return sc;
}

Scene load_scene(const std::filesystem::path& file) {
  return parse_scene(config::read_text(file), file);
}

}  // namespace ejecta::dem
