// The DEM engine's construction, particles and accessors; the engine's parts are named in
// system_impl.hpp.
#include "ejecta/dem/system.hpp"

#include <omp.h>

#include <cmath>
#include <numbers>

#include "ejecta/core/error.hpp"
#include "system_impl.hpp"

namespace ejecta::dem {

System::System(SystemOptions options, std::vector<Material> materials, Box box)
    : impl_(std::make_unique<Impl>()) {
  impl_->opt = options;
  impl_->mats = std::move(materials);
  impl_->box = box;
  impl_->nmat = static_cast<int>(impl_->mats.size());
  impl_->nthreads = options.threads > 0 ? options.threads : omp_get_max_threads();
  if (impl_->opt.effects.rolling && !impl_->opt.effects.friction)
    throw InputError("effect 'rolling' needs 'friction'");
}
System::~System() = default;
System::System(System&&) noexcept = default;
System& System::operator=(System&&) noexcept = default;

std::size_t System::add_particle(Vec3 x, Vec3 v, double radius, int material, int type) {
  Impl& s = *impl_;
  if (material < 0 || material >= s.nmat) throw InputError("particle material index out of range");
  if (!(radius > 0.0) || !std::isfinite(radius)) throw InputError("particle radius must be > 0");
  const Material& m = s.mats[material];
  const double mass = m.density * 4.0 / 3.0 * std::numbers::pi * radius * radius * radius;
  s.hot.push_back({x.x, x.y, x.z, radius, v.x, v.y, v.z, 1.0 / mass});
  s.vh.push_back(v);
  s.force.push_back({});
  if (s.friction()) {
    s.rot.push_back({0, 0, 0, 1.0 / (0.4 * mass * radius * radius)});
    s.torque.push_back({});
  }
  s.x_build.push_back(x);
  s.ids.push_back(s.next_id++);
  s.types.push_back(type);
  s.mat.push_back(material);
  if (s.sleeping()) {
    s.state.push_back(0);
    s.marks.push_back(0);
    s.calm.push_back(0);
    s.sleep_aux.push_back({});
  }
  return s.hot.size() - 1;
}

std::size_t System::size() const { return impl_->n(); }
double System::time() const { return impl_->t; }
double System::dt() const { return impl_->dt; }
long System::steps() const { return impl_->nstep; }
const SystemOptions& System::options() const { return impl_->opt; }
const std::vector<Material>& System::materials() const { return impl_->mats; }
const Box& System::box() const { return impl_->box; }
const std::vector<StepChange>& System::dt_history() const { return impl_->dt_log; }

Vec3 System::position(std::size_t i) const {
  const Hot& p = impl_->hot[i];
  return {p.x, p.y, p.z};
}
Vec3 System::velocity(std::size_t i) const {
  const Impl& s = *impl_;
  if (!s.started || i >= s.pending_from) return s.vh[i];
  if (s.asleep(i)) return {};
  const Vec3 a = s.accel(i);
  return {s.vh[i].x + 0.5 * s.dt * a.x, s.vh[i].y + 0.5 * s.dt * a.y,
          s.vh[i].z + 0.5 * s.dt * a.z};
}
Vec3 System::angular_velocity(std::size_t i) const {
  if (!impl_->friction()) return {};
  const Rot& w = impl_->rot[i];
  return {w.x, w.y, w.z};
}
double System::radius(std::size_t i) const { return impl_->hot[i].r; }
double System::mass(std::size_t i) const { return 1.0 / impl_->hot[i].inv_m; }
std::uint32_t System::id(std::size_t i) const { return impl_->ids[i]; }
int System::type(std::size_t i) const { return impl_->types[i]; }
int System::material(std::size_t i) const { return impl_->mat[i]; }

}  // namespace ejecta::dem
