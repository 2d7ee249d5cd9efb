// Emergence of the azimuthal pattern in a colliding curtain patch; see emergence.hpp.
#include "ejecta/studies/emergence.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"

namespace ejecta {

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kGravity = 9.81;

double launch_radius(const dem::Launch& l) {
  return std::hypot(l.position.x, l.position.y);
}

dem::KinematicSpec kinematic_spec(const EmergenceOptions& o) {
  dem::KinematicSpec k;
  k.enabled = true;
  k.law = o.law;
  k.fluctuation_ratio = o.fluctuation_ratio;
  k.correlated_fraction = 0.0;  // independent per-grain fluctuations: nothing correlated put in
  k.correlation_length = 0.0;
  k.grains = std::lround(o.density * static_cast<double>(o.law_grains));
  k.grain_radius = o.grain_radius;
  k.material = 0;
  k.surface_z = o.surface_z;
  k.collisions = o.collisions;
  k.batch_s = o.batch_s;
  k.cluster_angle = o.cluster_angle;
  k.cluster_grains = o.cluster_grains;
  return k;
}

// The scene the kinematic flight runs in: gravity, the one material, a box wide enough for the
// grid (no walls act), one thread (the study runs many small scenes side by side).
dem::Scene patch_scene(const EmergenceOptions& o) {
  dem::Scene sc;
  sc.name = "emergence";
  sc.system.model = dem::NormalModel::kHertz;
  sc.system.effects.gravity = true;
  sc.system.effects.friction = o.friction;
  sc.system.gravity = {0.0, 0.0, -kGravity};
  sc.system.threads = 1;
  sc.materials = {o.material};
  sc.box.lo = {-0.3, -0.3, 0.0};
  sc.box.hi = {0.3, 0.3, 0.5};
  sc.kinematic = kinematic_spec(o);
  sc.seed = o.seed;
  return sc;
}

Snapshot snapshot_of(const dem::System& s, double t, const dem::Box& box) {
  Snapshot snap;
  snap.time_s = t;
  snap.box_lo = {box.lo.x, box.lo.y, box.lo.z};
  snap.box_hi = {box.hi.x, box.hi.y, box.hi.z};
  snap.source = "emergence patch";
  for (std::size_t i = 0; i < s.size(); ++i) {
    const dem::Vec3 p = s.position(i), v = s.velocity(i);
    snap.add(s.id(i), 1, p.x, p.y, p.z, v.x, v.y, v.z, s.radius(i));
  }
  return snap;
}

// Free flight over dt from the state of `from`, without landing: a grain that falls below the
// surface leaves the analysis band, and where it landed is not needed.
Snapshot fly_on(const Snapshot& from, double dt) {
  Snapshot s = from;
  s.time_s = from.time_s.value_or(0.0) + dt;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (from.vx[i] == 0.0 && from.vy[i] == 0.0 && from.vz[i] == 0.0) continue;  // landed
    s.x[i] += from.vx[i] * dt;
    s.y[i] += from.vy[i] * dt;
    s.z[i] += from.vz[i] * dt - 0.5 * kGravity * dt * dt;
    s.vz[i] -= kGravity * dt;
  }
  return s;
}

ParticleAnalysisOptions analysis_options(const EmergenceOptions& o) {
  ParticleAnalysisOptions a;
  a.axis_mm = std::array<double, 2>{0.0, 0.0};
  a.bed_height_mm = o.surface_z * 1e3;
  a.band_lo_mm = (o.surface_z + o.grain_radius) * 1e3;  // in flight: the landed lie at z_s
  a.band_hi_mm = 1e6;
  a.bins = o.bins;
  a.fit_band = o.fit_band;
  a.significance_sigma = o.significance_sigma;
  return a;
}

EmergenceTime measure(const Snapshot& snap, double t_over_te, bool colliding,
                      const ParticleAnalysisOptions& a) {
  EmergenceTime e;
  e.t_s = snap.time_s.value_or(0.0);
  e.t_over_te = t_over_te;
  e.colliding = colliding;
  const ImpactAxis axis{0.0, 0.0, *a.bed_height_mm * 1e-3};
  e.analysis = analyse_particles(snap, axis, a);
  const ParticleAnalysis& p = e.analysis;
  if (p.status == "ok" && p.theta_rad && p.va_over_vr && *p.va_over_vr > 0.0) {
    e.ratio = *p.theta_rad / *p.va_over_vr;
    const double rt = p.theta_err_rad ? *p.theta_err_rad / *p.theta_rad : 0.0;
    const double rv = p.va_over_vr_err ? *p.va_over_vr_err / *p.va_over_vr : 0.0;
    e.ratio_err = *e.ratio * std::hypot(rt, rv);
  }
  return e;
}

std::optional<double> freeze_time(const std::vector<EmergenceTime>& times) {
  if (times.empty() || times.back().analysis.status != "ok") return std::nullopt;
  const double last = *times.back().analysis.theta_rad;
  const double last_err = times.back().analysis.theta_err_rad.value_or(0.0);
  std::optional<double> from;
  for (auto it = times.rbegin(); it != times.rend(); ++it) {
    const ParticleAnalysis& p = it->analysis;
    if (p.status != "ok") break;
    // The snapshots share their grains, but as the clusters drift apart each snapshot's P_n
    // scatter afresh about the same mean: two snapshots of one frozen pattern differ by their
    // errors.
    const double tol =
        std::max(0.1 * last, 2.0 * std::hypot(p.theta_err_rad.value_or(0.0), last_err));
    if (std::abs(*p.theta_rad - last) > tol) break;
    from = it->t_over_te;
  }
  return from;
}

}  // namespace

void validate(const EmergenceOptions& o) {
  auto bad = [](const std::string& what) { throw InputError("emergence: " + what); };
  if (!(o.patch_lo >= o.law.inner_radius && o.patch_hi > o.patch_lo &&
        o.patch_hi <= o.law.crater_radius))
    bad("the patch's launch radii must satisfy r_in <= patch_lo < patch_hi <= R");
  if (!(o.density > 0.0 && std::isfinite(o.density))) bad("density must be positive");
  if (o.law_grains <= 0) bad("law_grains must be positive");
  if (!(o.fluctuation_ratio >= 0.0 && std::isfinite(o.fluctuation_ratio)))
    bad("fluctuation_ratio must be >= 0");
  if (!(o.grain_radius > 0.0)) bad("grain_radius must be positive");
  if (!(o.collisions_end > 0.0 && std::isfinite(o.collisions_end)))
    bad("collisions_end must be positive");
  if (!(o.batch_s > 0.0)) bad("batch_s must be positive");
  if (o.times.empty()) bad("no snapshot times");
  for (std::size_t i = 0; i < o.times.size(); ++i)
    if (!(o.times[i] > 0.0 && std::isfinite(o.times[i])) ||
        (i > 0 && !(o.times[i] > o.times[i - 1])))
      bad("times must be positive and increasing");
  const std::string m = dem::validate(o.material);
  if (!m.empty()) bad(m);
  validate(analysis_options(o), "emergence");
}

std::vector<dem::Launch> patch_launches(const EmergenceOptions& o) {
  const std::vector<dem::Launch> all =
      dem::draw_launches(kinematic_spec(o), 0.0, 0.0, {0.0, 0.0, -kGravity}, o.seed);
  std::vector<dem::Launch> patch;
  for (const dem::Launch& l : all) {
    const double x = launch_radius(l);
    if (x >= o.patch_lo && x < o.patch_hi) patch.push_back(l);
  }
  return patch;  // draw_launches sorts by time; the filter keeps the order
}

EmergenceResult run_emergence(const EmergenceOptions& o) {
  validate(o);
  EmergenceResult res;
  const std::vector<dem::Launch> launches = patch_launches(o);
  res.grains = static_cast<long>(launches.size());
  std::vector<double> radii;
  for (const dem::Launch& l : launches) radii.push_back(launch_radius(l));
  if (radii.empty()) {
    res.status = "empty";
    res.message = "no grain is launched in the patch";
    return res;
  }
  std::nth_element(radii.begin(), radii.begin() + radii.size() / 2, radii.end());
  const double xm = radii[radii.size() / 2];
  const double alpha = o.law.angle_deg * kPi / 180.0;
  res.median_radius = xm;
  res.expansion_time_s = xm / (dem::launch_speed(o.law, xm, kGravity) * std::cos(alpha));
  const double area = kPi * (o.patch_hi * o.patch_hi - o.patch_lo * o.patch_lo);
  res.launch_coverage =
      static_cast<double>(res.grains) * kPi * o.grain_radius * o.grain_radius / area;
  const double t0 = dem::launch_time(o.law, xm), te = res.expansion_time_s;

  // The flight: with collisions the System up to collisions_end (or the last time, if earlier);
  // the snapshots after it fly on from the last one the System gave.
  const dem::Scene sc = patch_scene(o);
  std::vector<double> system_t;  // in t_e
  for (double t : o.times)
    if (!o.collisions || t <= o.collisions_end) system_t.push_back(t);
  if (o.collisions && (system_t.empty() || system_t.back() < o.collisions_end) &&
      o.collisions_end < o.times.back())
    system_t.push_back(o.collisions_end);
  dem::Scene run = sc;
  for (double t : system_t) run.times_ms.push_back((t0 + t * te) * 1e3);
  std::vector<Snapshot> snaps;
  dem::RunOptions ro;
  ro.write_snapshots = false;
  ro.on_snapshot = [&](const dem::SnapshotInfo& info, const dem::System& s) {
    snaps.push_back(snapshot_of(s, info.t_s, sc.box));
  };
  const dem::SceneResult sr = dem::run_kinematic_launches(run, launches, ro, o.friction);
  if (sr.status != "ok") {
    res.status = sr.status;
    res.message = sr.message;
    return res;
  }
  for (const dem::PhaseReport& ph : sr.phases)
    if (ph.name == "collisions") res.dt_s = ph.time_step.dt, res.joined = ph.particles;

  const ParticleAnalysisOptions a = analysis_options(o);
  for (std::size_t i = 0; i < o.times.size(); ++i) {
    const double t = o.times[i];
    if (i < snaps.size() && system_t[i] == t) {
      res.times.push_back(measure(snaps[i], t, o.collisions, a));
    } else {
      const Snapshot& last = snaps.back();
      const double dt = t0 + t * te - last.time_s.value_or(0.0);
      res.times.push_back(measure(fly_on(last, dt), t, false, a));
    }
  }
  res.freeze_t_over_te = freeze_time(res.times);
  return res;
}

}  // namespace ejecta
