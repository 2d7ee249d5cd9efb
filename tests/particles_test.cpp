// The dump reader and the particle-based analysis (docs/method.md section 12).
//
// Conventions are checked on tiny purpose-built snapshots with exact answers; the spectrum and fit
// on synthetic azimuthal densities with a known theta_c; the reader on the real LIGGGHTS dumps of
// data/liggghts and on crafted files in tests/data/particles/.
#include "ejecta/analysis/particles.hpp"

#include <gtest/gtest.h>
#include <zlib.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/dem/system.hpp"
#include "ejecta/stages/fit.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using ejecta::CraterMeasurement;
using ejecta::ImpactAxis;
using ejecta::InputError;
using ejecta::ParticleAnalysisOptions;
using ejecta::Snapshot;

namespace {

constexpr double kPi = std::numbers::pi;

const fs::path kData = fs::path(EJECTA_SOURCE_DIR) / "tests/data/particles";
const fs::path kLiggghts = fs::path(EJECTA_DATA_DIR) / "liggghts";

std::string dump_name(int step) {
  char name[64];
  std::snprintf(name, sizeof name, "dump_50k_v100.%06d.txt.gz", step);
  return name;
}
// The whole run at steps 0 and 16000; the steps between only above 75 mm (data/liggghts/README.md),
// which holds every grain the curtain band (83-120 mm) counts.
fs::path real_dump(int step) {
  return step == 0 || step == 16000 ? kLiggghts / dump_name(step)
                                    : kLiggghts / "above_75mm" / dump_name(step);
}

// A snapshot with a 20 x 20 cm box, floor z_f, no particles yet.
Snapshot empty_box(double floor_z = 0.0, std::int64_t step = 1) {
  Snapshot s;
  s.step = step;
  s.box_lo = {-0.1, -0.1, floor_z};
  s.box_hi = {0.1, 0.1, floor_z + 0.2};
  s.source = "test";
  return s;
}

void add(Snapshot& s, double x, double y, double z, double vx = 0, double vy = 0, double vz = 0,
         int type = 1) {
  s.add(static_cast<std::int64_t>(s.size()) + 1, type, x, y, z, vx, vy, vz, 0.001);
}

// The message of the InputError `f` throws ("" if none).
template <class F>
std::string input_error(F&& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

// Box index of azimuth phi for `bins` boxes over [-pi, pi).
int box_of(double phi, int bins = 512) {
  return static_cast<int>(std::floor((phi + kPi) / (2 * kPi) * bins)) % bins;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Reader

TEST(DumpReader, ReadsColumnsInAnyOrderAndSeveralTimesteps) {
  const auto snaps = ejecta::read_dump(kData / "two_steps.dump");
  ASSERT_EQ(snaps.size(), 2u);
  const Snapshot& a = snaps[0];
  EXPECT_EQ(a.step, 100);
  ASSERT_EQ(a.size(), 3u);
  EXPECT_EQ(a.box_lo[0], -0.1);
  EXPECT_EQ(a.box_hi[1], 0.15);
  EXPECT_EQ(a.box_lo[2], -0.01);
  EXPECT_EQ(a.box_hi[2], 0.2);
  // Line 2 of the atoms: "2 3.000 -0.03000 8 0.0015 0.04000 0.000 0.10000 0.125" in the order
  // type vz x id radius y vx z vy.
  EXPECT_EQ(a.id[1], 8);
  EXPECT_EQ(a.type[1], 2);
  EXPECT_EQ(a.x[1], -0.03);
  EXPECT_EQ(a.y[1], 0.04);
  EXPECT_EQ(a.z[1], 0.1);
  EXPECT_EQ(a.vx[1], 0.0);
  EXPECT_EQ(a.vy[1], 0.125);
  EXPECT_EQ(a.vz[1], 3.0);
  EXPECT_EQ(a.radius[1], 0.0015);
  EXPECT_EQ(a.vz[0], 0.0);  // "-0.000"
  EXPECT_EQ(a.vz[2], -1e-3);
  EXPECT_EQ(a.vy[0], -2.25);
  const Snapshot& b = snaps[1];
  EXPECT_EQ(b.step, 200);
  ASSERT_EQ(b.size(), 2u);
  EXPECT_EQ(b.box_hi[2], 0.25);  // shrink-wrapped bound grew
  EXPECT_EQ(b.vx[1], 0.25);
  EXPECT_EQ(b.source, (kData / "two_steps.dump").string());
}

TEST(DumpReader, GzipReadsTheSameAsPlain) {
  const auto plain = ejecta::read_dump(kData / "two_steps.dump");
  const auto gz = ejecta::read_dump(kData / "two_steps.dump.gz");
  ASSERT_EQ(gz.size(), plain.size());
  for (std::size_t i = 0; i < gz.size(); ++i) {
    EXPECT_EQ(gz[i].step, plain[i].step);
    EXPECT_EQ(gz[i].x, plain[i].x);
    EXPECT_EQ(gz[i].vz, plain[i].vz);
    EXPECT_EQ(gz[i].id, plain[i].id);
  }
}

// The DEM's dump writer formats and compresses a large system in one slice per thread, each slice
// a gzip member of its own: the reader takes the members as one stream, and the text is the same
// whatever the thread count.
TEST(DumpWriter, GzipMembersOfEachThreadReadAsOneFile) {
  namespace dem = ejecta::dem;
  const ejecta::test::TempDir tmp;
  auto bytes = [](const fs::path& f, bool gzip) {
    std::string text;
    gzFile in = gzopen(f.c_str(), "rb");  // reads plain files as they are
    char buf[1 << 16];
    for (int n; (n = gzread(in, buf, sizeof buf)) > 0;) text.append(buf, n);
    gzclose(in);
    EXPECT_EQ(gzip, text.size() > fs::file_size(f)) << f;
    return text;
  };
  // The gzip members in a file: inflated one after another to the end.
  auto members = [](const fs::path& f) {
    std::ifstream in(f, std::ios::binary);
    const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    z_stream z{};
    EXPECT_EQ(inflateInit2(&z, 15 + 16), Z_OK);
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
    z.avail_in = static_cast<uInt>(data.size());
    std::vector<Bytef> out(1 << 16);
    int count = 0;
    while (z.avail_in > 0) {
      z.next_out = out.data();
      z.avail_out = static_cast<uInt>(out.size());
      const int rc = inflate(&z, Z_NO_FLUSH);
      if (rc == Z_STREAM_END) {
        ++count;
        inflateReset(&z);
      } else if (rc != Z_OK) {
        ADD_FAILURE() << f << ": inflate " << rc;
        break;
      }
    }
    inflateEnd(&z);
    return count;
  };
  constexpr int kGrains = 50000;
  std::vector<std::string> texts;
  for (int threads : {1, 2}) {
    dem::SystemOptions o;
    o.threads = threads;
    dem::System s(o, {dem::Material{}}, dem::Box{});
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-0.09, 0.09);
    for (int i = 0; i < kGrains; ++i)
      s.add_particle({u(rng), u(rng), 0.1 + u(rng)}, {u(rng), u(rng), 100 * u(rng)},
                     0.7e-3 * (1 + u(rng)), 0, 1 + i % 2);
    const fs::path gz = tmp / ("t" + std::to_string(threads) + ".txt.gz");
    const fs::path plain = tmp / ("t" + std::to_string(threads) + ".txt");
    dem::write_dump(s, 1234, gz, true);
    dem::write_dump(s, 1234, plain, false);
    EXPECT_EQ(members(gz), threads);  // 50,000 grains: a slice per thread
    const std::string text = bytes(gz, true);
    EXPECT_EQ(text, bytes(plain, false)) << threads << " threads";
    texts.push_back(text);
    const std::vector<Snapshot> snaps = ejecta::read_dump(gz);
    ASSERT_EQ(snaps.size(), 1u);
    ASSERT_EQ(snaps[0].size(), static_cast<std::size_t>(kGrains));
    EXPECT_EQ(snaps[0].step, 1234);
    for (std::size_t i : {std::size_t{0}, std::size_t{kGrains / 2}, std::size_t{kGrains - 1}}) {
      EXPECT_EQ(snaps[0].id[i], static_cast<std::int64_t>(i) + 1);
      EXPECT_EQ(snaps[0].type[i], 1 + static_cast<int>(i) % 2);
      EXPECT_NEAR(snaps[0].x[i], s.position(i).x, 1e-9 * 0.1);  // %.9g
      EXPECT_NEAR(snaps[0].vz[i], s.velocity(i).z, 1e-8 * 9);
      EXPECT_NEAR(snaps[0].radius[i], s.radius(i), 1e-9 * 1.4e-3);
    }
  }
  EXPECT_EQ(texts[0], texts[1]);
}

TEST(DumpReader, OptionalColumnsTakeDefaultsAndCrlfIsAccepted) {
  ejecta::DumpReadOptions options;
  options.default_radius_m = 0.0007;
  options.default_type = 3;
  const auto snaps = ejecta::read_dump(kData / "no_radius_crlf.dump", options);
  ASSERT_EQ(snaps.size(), 1u);
  const Snapshot& s = snaps[0];
  ASSERT_EQ(s.size(), 2u);
  EXPECT_EQ(s.step, 5);
  EXPECT_EQ(s.id, (std::vector<std::int64_t>{1, 2}));
  EXPECT_EQ(s.type, (std::vector<int>{3, 3}));
  EXPECT_EQ(s.radius, (std::vector<double>{0.0007, 0.0007}));
  EXPECT_EQ(s.vz[1], 6.0);
}

TEST(DumpReader, MalformedFilesNameFileAndLine) {
  const std::string truncated = input_error([] { ejecta::read_dump(kData / "truncated.dump"); });
  EXPECT_NE(truncated.find("truncated.dump:12:"), std::string::npos) << truncated;
  EXPECT_NE(truncated.find("2 of 3 atoms"), std::string::npos) << truncated;

  const std::string bad = input_error([] { ejecta::read_dump(kData / "bad_number.dump"); });
  EXPECT_NE(bad.find("bad_number.dump:11:"), std::string::npos) << bad;
  EXPECT_NE(bad.find("0.04x00"), std::string::npos) << bad;

  const std::string count = input_error([] { ejecta::read_dump(kData / "wrong_count.dump"); });
  EXPECT_NE(count.find("wrong_count.dump:12:"), std::string::npos) << count;
  EXPECT_NE(count.find("expected 9 values"), std::string::npos) << count;

  const std::string gz = input_error([] { ejecta::read_dump(kData / "truncated.dump.gz"); });
  EXPECT_NE(gz.find("truncated.dump.gz"), std::string::npos) << gz;

  const std::string missing = input_error([] { ejecta::read_dump(kData / "no_such.dump"); });
  EXPECT_NE(missing.find("no_such.dump"), std::string::npos) << missing;
}

TEST(DumpReader, MalformedTextNamesLine) {
  const std::string head =
      "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n";
  auto error_of = [](const std::string& text) {
    return input_error([&] { ejecta::parse_dump(text, "mem.dump"); });
  };
  // More atom lines than NUMBER OF ATOMS.
  EXPECT_NE(error_of(head + "ITEM: ATOMS x y z vx vy vz\n1 1 1 0 0 0\n1 1 1 0 0 0\n1 1 1 0 0 0\n")
                .find("mem.dump:12:"),
            std::string::npos);
  // A required column missing.
  const std::string no_vz = error_of(head + "ITEM: ATOMS x y z vx vy\n1 1 1 0 0\n1 1 1 0 0\n");
  EXPECT_NE(no_vz.find("mem.dump:9:"), std::string::npos) << no_vz;
  EXPECT_NE(no_vz.find("vz"), std::string::npos) << no_vz;
  // A non-finite value and a non-integer count.
  EXPECT_NE(error_of(head + "ITEM: ATOMS x y z vx vy vz\n1 1 nan 0 0 0\n1 1 1 0 0 0\n")
                .find("mem.dump:10:"),
            std::string::npos);
  EXPECT_NE(error_of("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2.5\n").find("mem.dump:4:"),
            std::string::npos);
  // Cut inside the header, and nothing at all.
  EXPECT_NE(error_of("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n").find("mem.dump:4:"),
            std::string::npos);
  EXPECT_NE(error_of("\n\n").find("mem.dump"), std::string::npos);
}

TEST(DumpReader, RealLiggghtsDumps) {
  const auto snaps = ejecta::read_dump(real_dump(16000));
  ASSERT_EQ(snaps.size(), 1u);
  const Snapshot& s = snaps[0];
  EXPECT_EQ(s.step, 16000);
  ASSERT_EQ(s.size(), 50043u);
  EXPECT_EQ(s.box_lo, (std::array<double, 3>{-0.101, -0.101, 0.0}));
  EXPECT_EQ(s.box_hi, (std::array<double, 3>{0.101, 0.101, 0.241233}));
  EXPECT_EQ(s.id.front(), 1);
  EXPECT_EQ(s.id.back(), 50043);
  // The file's first atom line: "1 1 -0.04433 0.04766 0.04951 0.001 -0.002 0.012 0.0020".
  EXPECT_EQ(s.x[0], -0.04433);
  EXPECT_EQ(s.vz[0], 0.012);
  EXPECT_EQ(s.radius[0], 0.002);
  int projectile = 0;
  for (std::size_t i = 0; i < s.size(); ++i) projectile += s.type[i] == 2;
  EXPECT_EQ(projectile, 43);
}

// ---------------------------------------------------------------------------------------------
// Conventions (docs/method.md 12), each on a tiny input

TEST(ParticleBand, EdgesAreInclusiveBelowExclusiveAboveRelativeToTheFloor) {
  const double zf = -0.0125;  // a floor below z = 0: heights count from it, not from z = 0
  Snapshot s = empty_box(zf);
  add(s, 0.05, 0, zf + 0.083);         // 83 mm: in
  add(s, 0.05, 0, zf + 0.12);          // 120 mm: out
  add(s, 0.05, 0, zf + 0.08299);       // 82.99 mm: out
  add(s, 0.05, 0, zf + 0.11999);       // 119.99 mm: in
  add(s, 0.05, 0, 0.11, 0, 0, 0, 2);   // 122.5 mm above the floor (110 above z = 0): out
  add(s, 0.05, 0, 0.075, 0, 0, 0, 2);  // 87.5 mm above the floor, any type: in
  const auto r = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07});
  EXPECT_EQ(r.particles, 3);
  EXPECT_EQ(r.floor_z, zf);

  ParticleAnalysisOptions narrow;
  narrow.band_lo_mm = 85.0;
  narrow.band_hi_mm = 90.0;
  EXPECT_EQ(ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07}, narrow).particles, 1);
}

TEST(ParticleAzimuth, BoxesCountAboutTheGivenAxis) {
  Snapshot s = empty_box();
  const double xi = 0.010, yi = -0.005, z = 0.1, d = 0.02;
  add(s, xi + d, yi, z);         // phi = 0
  add(s, xi, yi + d, z);         // phi = pi / 2
  add(s, xi - d, yi, z);         // phi = +pi: the direction of -pi, box 0
  add(s, xi - d, yi - 1e-9, z);  // phi just above -pi: box 0
  add(s, xi, yi - d, z);         // phi = -pi / 2
  const auto r = ejecta::analyse_particles(s, ImpactAxis{xi, yi, 0.07});
  ASSERT_EQ(r.counts.size(), 512u);
  EXPECT_EQ(r.counts[256], 1);
  EXPECT_EQ(r.counts[384], 1);
  EXPECT_EQ(r.counts[0], 2);
  EXPECT_EQ(r.counts[128], 1);
  // About the box centre instead, the first particle sits at atan2(-5, 30): another box.
  const auto c = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07});
  EXPECT_EQ(c.counts[256], 0);
  EXPECT_EQ(c.counts[box_of(std::atan2(-0.005, 0.030))], 1);
}

TEST(ParticleAxis, DefaultsToTheBoxCentreAndBedSurfaceAtStepZero) {
  Snapshot t0 = empty_box(0.0, 0);
  t0.box_lo = {-0.1, -0.2, 0.0};
  t0.box_hi = {0.3, 0.2, 0.2};             // centre (0.1, 0)
  add(t0, 0.100, 0.0, 0.070);              // bed grain on the axis
  add(t0, 0.112, 0.0, 0.072);              // bed grain 12 mm off: within 13 mm, the highest
  add(t0, 0.114, 0.0, 0.090);              // higher, but 14 mm off: ignored
  add(t0, 0.100, 0.0, 0.085, 0, 0, 0, 2);  // projectile grain on the axis: ignored
  Snapshot later = empty_box(0.0, 8000);
  std::vector<Snapshot> series{later, t0};

  std::string note;
  const ImpactAxis axis = ejecta::resolve_axis(series, {}, &note);
  EXPECT_DOUBLE_EQ(axis.x, 0.1);
  EXPECT_DOUBLE_EQ(axis.y, 0.0);
  EXPECT_DOUBLE_EQ(axis.z0, 0.072);
  EXPECT_NE(note.find("step 0"), std::string::npos);

  // A given axis moves the search: about (0.114, 0) the 90 mm grain is the highest.
  ParticleAnalysisOptions given;
  given.axis_mm = std::array<double, 2>{114.0, 0.0};
  EXPECT_DOUBLE_EQ(ejecta::resolve_axis(series, given).z0, 0.090);

  // Without a step-0 snapshot z_0 must be given.
  std::vector<Snapshot> no_t0{later};
  EXPECT_NE(input_error([&] { ejecta::resolve_axis(no_t0, {}); }).find("--bed-height-mm"),
            std::string::npos);
  ParticleAnalysisOptions bed;
  bed.bed_height_mm = 71.5;
  EXPECT_DOUBLE_EQ(ejecta::resolve_axis(no_t0, bed).z0, 0.0715);
  EXPECT_DOUBLE_EQ(ejecta::resolve_axis(no_t0, bed).x, 0.0);  // that box's centre
}

TEST(ParticleVelocity, RadialIsSphericalAboutTheImpactPoint) {
  // A grain on the 45 deg line from c moving straight away from it at 10 m/s: v_r = 10, not the
  // horizontal 10 cos 45 = 7.07.
  Snapshot s = empty_box();
  const ImpactAxis c{0.0, 0.0, 0.07};
  const double d = 0.03, v = 10.0;
  add(s, d, 0.0, c.z0 + d, v / std::sqrt(2.0), 0.0, v / std::sqrt(2.0));
  const auto r = ejecta::analyse_particles(s, c);
  ASSERT_TRUE(r.mean_vr);
  EXPECT_NEAR(*r.mean_vr, 10.0, 1e-12);
  EXPECT_NEAR(*r.mean_va_abs, 0.0, 1e-12);
}

TEST(ParticleVelocity, AzimuthalIsAlongPhiHatAndAveragedInAbsoluteValue) {
  Snapshot s = empty_box();
  const ImpactAxis c{0.0, 0.0, 0.1};
  const double d = 0.03;
  add(s, d, 0.0, 0.1, 0.0, 3.0, 0.0);   // phi = 0, phi_hat = +y: v_a = +3
  add(s, 0.0, d, 0.1, -3.0, 0.0, 0.0);  // phi = pi/2, phi_hat = -x: v_a = +3
  add(s, -d, 0.0, 0.1, 0.0, 3.0, 0.0);  // phi = pi, phi_hat = -y: v_a = -3
  const auto r = ejecta::analyse_particles(s, c);
  EXPECT_NEAR(*r.mean_va, 1.0, 1e-12);
  EXPECT_NEAR(*r.mean_va_abs, 3.0, 1e-12);
  EXPECT_NEAR(*r.mean_vr, 0.0, 1e-12);
  EXPECT_FALSE(r.va_over_vr);  // no outward motion: no ratio, not Infinity
}

TEST(ParticleVelocity, RatioAndItsErrorFromTheMeansStandardErrors) {
  Snapshot s = empty_box();
  const ImpactAxis c{0.0, 0.0, 0.1};
  add(s, 0.03, 0.0, 0.1, 10.0, 1.0, 0.0);  // v_r = 10, v_a = +1
  add(s, 0.0, 0.03, 0.1, 3.0, 30.0, 0.0);  // v_r = 30, v_a = -3
  const auto r = ejecta::analyse_particles(s, c);
  // mean |v_a| = 2 +- 1, mean v_r = 20 +- 10: ratio 0.1 +- 0.1 sqrt(0.5^2 + 0.5^2).
  EXPECT_NEAR(*r.mean_va_abs_err, 1.0, 1e-12);
  EXPECT_NEAR(*r.mean_vr_err, 10.0, 1e-12);
  EXPECT_NEAR(*r.va_over_vr, 0.1, 1e-12);
  EXPECT_NEAR(*r.va_over_vr_err, 0.1 * std::sqrt(0.5), 1e-12);
}

TEST(ParticleTime, FromStepTimesDtAndCraterTime) {
  Snapshot s = empty_box(0.0, 8000);
  ParticleAnalysisOptions o;
  EXPECT_FALSE(ejecta::analyse_particles(s, {}, o).t_ms);
  EXPECT_FALSE(ejecta::analyse_particles(s, {}, o).t_over_tau);
  o.dt_s = 5e-6;
  const auto r = ejecta::analyse_particles(s, {}, o);
  EXPECT_NEAR(*r.t_ms, 40.0, 1e-9);
  EXPECT_NEAR(*r.t_over_tau, 0.040 / std::sqrt(0.155 / 9.81), 1e-9);  // D_c default 155 mm
  // A DEM snapshot that knows its own time: used when no dt is given.
  Snapshot dem = s;
  dem.time_s = 0.0315;
  EXPECT_NEAR(*ejecta::analyse_particles(dem, {}).t_ms, 31.5, 1e-9);
  o.crater_diameter_mm = 200.0;
  EXPECT_NEAR(*ejecta::analyse_particles(s, {}, o).t_over_tau, 0.040 / std::sqrt(0.2 / 9.81), 1e-9);
}

TEST(ParticleStatus, SparseBelowOneParticlePerBox) {
  // 511 grains in the band, all in 8 tight clusters (a strong signal), plus 2000 below it.
  auto make = [](int in_band) {
    Snapshot s = empty_box();
    for (int i = 0; i < in_band; ++i) {
      const double phi = 2 * kPi * (i % 8) / 8 + 1e-4 * (i / 8);
      add(s, 0.05 * std::cos(phi), 0.05 * std::sin(phi), 0.1);
    }
    for (int i = 0; i < 2000; ++i) add(s, 0.05, 0.0, 0.05);
    return s;
  };
  const auto sparse = ejecta::analyse_particles(make(511), ImpactAxis{0, 0, 0.07});
  EXPECT_EQ(sparse.particles, 511);
  EXPECT_EQ(sparse.status, "sparse");
  EXPECT_FALSE(sparse.theta_rad);
  EXPECT_FALSE(sparse.theta_err_rad);
  // One more grain and the same clusters pass both tests.
  const auto full = ejecta::analyse_particles(make(512), ImpactAxis{0, 0, 0.07});
  EXPECT_EQ(full.particles, 512);
  EXPECT_GT(*full.significance, 5.0);
  EXPECT_NE(full.status, "sparse");
}

TEST(ParticleStatus, UnresolvedWhenThePatternIsNarrowerThanTwoBoxes) {
  // 2048 grains in one box: the counts are a delta, the power exactly flat (N^2 at every n), so the
  // fit finds B ~ 0 and theta_c is below two boxes (2 x 2 pi / 512): no theta_c, but A and B kept.
  Snapshot s = empty_box();
  for (int i = 0; i < 2048; ++i) add(s, 0.05, 1e-8 * i, 0.1);  // within 4e-4 rad of phi = 0
  const auto r = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07});
  ASSERT_EQ(r.particles, 2048);
  EXPECT_EQ(r.counts[256], 2048);
  EXPECT_EQ(r.status, "unresolved") << r.message;
  EXPECT_FALSE(r.theta_rad);
  ASSERT_TRUE(r.B_rad2);
  EXPECT_LT(std::sqrt(*r.B_rad2), 2 * 2 * kPi / 512);
  EXPECT_NEAR(*r.A, 2048.0 * 2048.0, 1e-6 * 2048.0 * 2048.0);
}

TEST(ParticleStatus, UniformParticlesSitOnThePoissonFloorAndAreSparse) {
  // N uniform random grains: every P_n (0 < n < bins/2) has mean N, the floor. The mean over the
  // 255 harmonics has standard error N / sqrt(255) (6%); we allow 4 of them. The significance is
  // then ~ N(0, 1): |z| < 4 and the status "sparse" although N >> 512.
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-kPi, kPi);
  Snapshot s = empty_box();
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const double phi = u(rng);
    add(s, 0.05 * std::cos(phi), 0.05 * std::sin(phi), 0.1);
  }
  const auto r = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07});
  EXPECT_EQ(r.particles, n);
  EXPECT_EQ(r.poisson_floor, n);
  double mean = 0.0;
  for (int k = 1; k < 256; ++k) mean += r.power[k] / 255.0;
  EXPECT_NEAR(mean / n, 1.0, 4.0 / std::sqrt(255.0));
  ASSERT_TRUE(r.significance);
  EXPECT_LT(std::fabs(*r.significance), 4.0);
  EXPECT_EQ(r.status, "sparse");
  EXPECT_FALSE(r.theta_rad);
}

// ---------------------------------------------------------------------------------------------
// theta_c from a known azimuthal density

namespace {

// Density f(phi) = (1 + sum_n a_n cos(n phi + psi_n)) / 2 pi, n = 1 .. 200, with
// a_n = a0 exp(-B k_n^2 / 2), k_n = n / 2 pi, so that the counts' power is
// N^2 a_n^2 / 4 sinc^2(pi n / bins) = (N^2 a0^2 / 4) exp(-B k^2) sinc^2: a Gaussian with
// B = theta_c^2, times the boxes' smoothing. a0 = 0.03 keeps f > 0 (asserted): the modulation's
// rms is a0 sqrt(sum exp(-B k^2) / 2) ~ 0.2. Phases from a fixed mt19937 seed.
struct Density {
  double theta_c, a0;
  std::vector<double> a, psi;
  Density(double theta, double amplitude, unsigned seed) : theta_c(theta), a0(amplitude) {
    std::mt19937 rng(seed);
    a.resize(201);
    psi.resize(201);
    for (int n = 1; n <= 200; ++n) {
      const double k = n / (2 * kPi);
      a[n] = a0 * std::exp(-theta_c * theta_c * k * k / 2);
      psi[n] = 2 * kPi * (rng() / 4294967296.0);
    }
  }
  // The probability of [-pi, phi).
  double cdf(double phi) const {
    double c = (phi + kPi) / (2 * kPi);
    for (int n = 1; n <= 200; ++n) {
      c += a[n] / (2 * kPi * n) * (std::sin(n * phi + psi[n]) - std::sin(-n * kPi + psi[n]));
    }
    return c;
  }
};

// Grains at radius 50 mm, height 100 mm, at azimuths phi.
Snapshot ring(const std::vector<double>& phis) {
  Snapshot s = empty_box();
  for (double phi : phis) add(s, 0.05 * std::cos(phi), 0.05 * std::sin(phi), 0.1);
  return s;
}

// The fitted theta_c of a noise-free power (N^2 a0^2 / 4) exp(-B k^2) [sinc^2] over n = 10..80.
double expected_theta(const Density& f, double n_particles, bool smoothed, int bins = 512) {
  std::vector<double> k, p;
  for (int n = 10; n <= 80; ++n) {
    const double u = kPi * n / bins, s = std::sin(u) / u;
    k.push_back(n / (2 * kPi));
    p.push_back(n_particles * n_particles * f.a[n] * f.a[n] / 4 * (smoothed ? s * s : 1.0));
  }
  return ejecta::fit_gaussian(k, p).lambda;
}

}  // namespace

TEST(ParticleTheta, RecoveredFromExactBoxCounts) {
  // Each box j holds round(N * integral of f over it) grains at random azimuths within the box:
  // the counts are the density's box integrals up to rounding. Rounding is white noise of power
  // w ~ bins / 12 ~ 43; with a signal S >= 3e7 over the fit band (N = 512000) it moves each P_n by
  // the cross term, sqrt(2 S w) / S ~ 0.16%, hence theta_c by ~0.06% (the fit's reported error).
  // Tolerances: 0.3% against the noise-free prediction, 0.5% against the truth.
  const Density f(0.06, 0.03, 7);
  const int bins = 512, per_box = 1000;
  const double n_total = static_cast<double>(bins) * per_box;
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> phis;
  double total = 0.0;
  for (int j = 0; j < bins; ++j) {
    const double lo = -kPi + 2 * kPi * j / bins, hi = -kPi + 2 * kPi * (j + 1) / bins;
    const double p = f.cdf(hi) - f.cdf(lo);
    ASSERT_GT(p, 0.0);
    const int count = static_cast<int>(std::lround(n_total * p));
    for (int i = 0; i < count; ++i) phis.push_back(lo + (hi - lo) * (0.02 + 0.96 * u(rng)));
    total += p;
  }
  ASSERT_NEAR(total, 1.0, 1e-12);
  const Snapshot s = ring(phis);

  // The paper's default: the power as it is, so the boxes' smoothing (sinc^2, ~ +5e-4 rad^2 on B)
  // is in the answer: theta_c comes out ~7% high, exactly as the smoothed Gaussian predicts.
  const auto plain = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07});
  ASSERT_EQ(plain.status, "ok") << plain.message;
  const double smoothed = expected_theta(f, static_cast<double>(phis.size()), true);
  EXPECT_NEAR(*plain.theta_rad / smoothed, 1.0, 0.003);
  EXPECT_GT(*plain.theta_rad / 0.06, 1.03);

  // With the box-size correction the true theta_c comes back.
  ParticleAnalysisOptions corrected;
  corrected.box_size_correction = true;
  const auto fixed = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07}, corrected);
  ASSERT_EQ(fixed.status, "ok") << fixed.message;
  EXPECT_NEAR(*fixed.theta_rad / 0.06, 1.0, 0.005);
  EXPECT_NEAR(*fixed.theta_rad / expected_theta(f, static_cast<double>(phis.size()), false), 1.0,
              0.003);
  EXPECT_LT(*fixed.theta_err_rad, 0.003 * 0.06);
}

TEST(ParticleTheta, RecoveredFromPoissonSampledGrains) {
  // 1e6 grains drawn independently from f (inverse CDF on a 2^16-cell table): the counts carry
  // Poisson noise, P_n = S_n + noise of mean N (the floor) and rms ~ sqrt(2 S_n N). With
  // N = 1e6 and a0 = 0.03, S_n / N = N a0^2 / 4 exp(-B k^2) is 120-225 over the fit band, so each
  // P_n scatters by 9-13% and theta_c by ~4% (the fit's own error estimate). With the floor
  // subtracted and the box correction, E[P_n] is the exact Gaussian: theta_c must lie within
  // 3 reported standard errors of the truth, and that error must be below 6% so that the check
  // has teeth.
  const Density f(0.06, 0.03, 11);
  const int cells = 1 << 16;
  std::vector<double> table(cells + 1);
  for (int i = 0; i <= cells; ++i) table[i] = f.cdf(-kPi + 2 * kPi * i / cells);
  for (int i = 0; i < cells; ++i) ASSERT_GT(table[i + 1], table[i]);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const int n = 1000000;
  std::vector<double> phis(n);
  for (int i = 0; i < n; ++i) {
    const double q = table[0] + u(rng) * (table[cells] - table[0]);
    const auto it = std::upper_bound(table.begin(), table.end(), q);
    const int cell = std::clamp(static_cast<int>(it - table.begin()) - 1, 0, cells - 1);
    const double t = (q - table[cell]) / (table[cell + 1] - table[cell]);
    phis[i] = -kPi + 2 * kPi * (cell + t) / cells;
  }
  const Snapshot s = ring(phis);
  ParticleAnalysisOptions o;
  o.subtract_poisson_floor = true;
  o.box_size_correction = true;
  const auto r = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07}, o);
  ASSERT_EQ(r.status, "ok") << r.message;
  EXPECT_GT(*r.significance, 100.0);
  ASSERT_TRUE(r.theta_err_rad);
  EXPECT_LT(*r.theta_err_rad / 0.06, 0.06);
  EXPECT_NEAR(*r.theta_rad, 0.06, 3.0 * *r.theta_err_rad)
      << "theta " << *r.theta_rad << " +- " << *r.theta_err_rad;
}

// ---------------------------------------------------------------------------------------------
// The real LIGGGHTS run: the README's band counts, all sparse

TEST(ParticleSeries, RealDumpsGiveTheReadmeCountsAndSparse) {
  std::vector<Snapshot> snaps;
  for (int step : {16000, 8000, 0, 12000}) {
    for (auto& s : ejecta::read_dump(real_dump(step))) snaps.push_back(std::move(s));
  }
  ParticleAnalysisOptions o;
  o.dt_s = 5e-6;
  const auto series = ejecta::analyse_series(snaps, o);
  // z_0: the highest bed grain within 13 mm of the box centre at step 0 (checked by awk: 71.11 mm).
  EXPECT_NEAR(series.axis.z0, 0.07111, 1e-12);
  EXPECT_EQ(series.axis.x, 0.0);
  ASSERT_EQ(series.times.size(), 4u);
  const std::int64_t steps[] = {0, 8000, 12000, 16000};
  const int counts[] = {36, 51, 62, 44};  // README: 51, 62, 44 at 40, 60, 80 ms
  for (int i = 0; i < 4; ++i) {
    const auto& t = series.times[i];
    EXPECT_EQ(t.step, steps[i]);
    EXPECT_NEAR(*t.t_ms, steps[i] * 5e-3, 1e-9);
    EXPECT_EQ(t.particles, counts[i]) << "step " << t.step;
    EXPECT_EQ(t.status, "sparse");
    EXPECT_FALSE(t.theta_rad);
  }
  // The rising curtain moves outward: a positive ratio with an error.
  EXPECT_GT(*series.times[1].va_over_vr, 0.0);
  EXPECT_TRUE(series.times[1].va_over_vr_err);
}

// ---------------------------------------------------------------------------------------------
// Crater from the bed surface

namespace {

// A bed surface of 1 mm grains on a square lattice (two layers) about the box centre, its centre
// height z0 + profile(rho) (mm), with fast "ejecta" above it that must not count as surface.
Snapshot cratered_bed(double z0_mm, double (*profile)(double)) {
  Snapshot s = empty_box();
  for (double x = -99.0; x <= 99.0; x += 2.0) {
    for (double y = -99.0; y <= 99.0; y += 2.0) {
      const double zs = z0_mm + profile(std::hypot(x, y));
      add(s, x * 1e-3, y * 1e-3, zs * 1e-3);
      add(s, x * 1e-3, y * 1e-3, (zs - 2.0) * 1e-3);
      if (std::fmod(x + y + 198.0, 14.0) == 0.0)  // a curtain: fast grains well above the rim
        add(s, x * 1e-3, y * 1e-3, (zs + 30.0) * 1e-3, 0.0, 0.0, 3.0);
    }
  }
  return s;
}

// A bowl 20 mm deep inside rho = 40 mm, a 6 mm rim at 50 mm, an ejecta blanket decaying outside.
double bowl(double rho) {
  if (rho < 40.0) return -20.0 * (1.0 - (rho / 40.0) * (rho / 40.0));
  if (rho < 50.0) return 6.0 * (rho - 40.0) / 10.0;
  return 6.0 * std::exp(-(rho - 50.0) / 12.0);
}

double flat(double) { return 0.0; }

}  // namespace

TEST(ParticleCrater, RimToRimDiameterDepthAndRimOfAKnownBowl) {
  const Snapshot s = cratered_bed(70.0, bowl);
  const ImpactAxis axis{0.0, 0.0, 0.070};
  const CraterMeasurement c = ejecta::measure_crater(s, axis);
  ASSERT_EQ(c.status, "ok") << c.message;
  EXPECT_DOUBLE_EQ(c.ring_mm, 4.0);  // four grain radii
  EXPECT_NEAR(*c.diameter_mm, 100.0, c.ring_mm);  // the rim at 50 mm, within a ring
  EXPECT_NEAR(*c.depth_mm, 20.0, 2.0);            // a lattice ring's lowest median is near the axis
  EXPECT_NEAR(*c.rim_height_mm, 6.0, 1.0);
  ASSERT_EQ(c.ring_centre_mm.size(), c.surface_mm.size());
  // The fast grains 30 mm up are not surface: every ring's surface is within a grain of the bowl.
  for (std::size_t k = 0; k < c.surface_mm.size(); ++k)
    EXPECT_LT(c.surface_mm[k], bowl(c.ring_centre_mm[k]) + 2.5) << c.ring_centre_mm[k];
  // Counting the fast grains as surface (rest speed above theirs) puts a false rim on the curtain.
  ejecta::CraterOptions all;
  all.rest_speed = 10.0;
  const CraterMeasurement wrong = ejecta::measure_crater(s, axis, all);
  EXPECT_GT(*wrong.rim_height_mm, 20.0);
}

TEST(ParticleCrater, FlatBedHasNoCraterAndNoRestingGrainsNoBed) {
  const ImpactAxis axis{0.0, 0.0, 0.070};
  const CraterMeasurement flat_bed = ejecta::measure_crater(cratered_bed(70.0, flat), axis);
  EXPECT_EQ(flat_bed.status, "no_crater");
  EXPECT_FALSE(flat_bed.diameter_mm);
  Snapshot flying = empty_box();
  add(flying, 0.0, 0.0, 0.1, 0.0, 0.0, 5.0);
  EXPECT_EQ(ejecta::measure_crater(flying, axis).status, "no_bed");
  ejecta::CraterOptions bad;
  bad.sectors = 2;
  EXPECT_NE(input_error([&] { ejecta::measure_crater(flying, axis, bad); }), "");
}

TEST(ParticleCrater, SeriesUsesTheMeasuredDiameterForTauOnlyWhenAsked) {
  std::vector<Snapshot> snaps{cratered_bed(70.0, flat), cratered_bed(70.0, bowl)};
  snaps[0].step = 0;
  snaps[1].step = 1000;
  ParticleAnalysisOptions o;
  o.dt_s = 1e-5;  // the second snapshot at 10 ms
  o.bed_height_mm = 70.0;
  const auto plain = ejecta::analyse_series(snaps, o);
  EXPECT_FALSE(plain.crater);
  EXPECT_NEAR(*plain.times[1].t_over_tau, 10.0 / ejecta::crater_time_ms(155.0, 9.81), 1e-12);
  o.crater_from_bed = true;
  const auto measured = ejecta::analyse_series(snaps, o);
  ASSERT_TRUE(measured.crater);
  ASSERT_EQ(measured.crater->status, "ok");
  EXPECT_EQ(measured.crater->step, 1000);  // the latest snapshot
  const double d = *measured.crater->diameter_mm;
  EXPECT_NEAR(*measured.times[1].t_over_tau, 10.0 / ejecta::crater_time_ms(d, 9.81), 1e-12);
  const nlohmann::json j = ejecta::curtain_to_json(measured);
  EXPECT_EQ(j["crater"]["status"], "ok");
  EXPECT_DOUBLE_EQ(j["crater_diameter_mm"].get<double>(), d);
  EXPECT_NE(j["crater_diameter_note"].get<std::string>().find("measured"), std::string::npos);
  // A given diameter wins over the measurement.
  o.crater_diameter_mm = 155.0;
  EXPECT_FALSE(ejecta::analyse_series(snaps, o).crater);
}

// The 2 mm LIGGGHTS run at 80 ms: a crater, smaller than the paper's 15.5 cm (its launch radii
// were 14-46 mm, kinematic_test), inside the 20 cm box.
TEST(ParticleCrater, RealDumpAtEightyMilliseconds) {
  std::vector<Snapshot> snaps;
  for (int step : {0, 16000})
    for (auto& s : ejecta::read_dump(real_dump(step))) snaps.push_back(std::move(s));
  ParticleAnalysisOptions o;
  o.dt_s = 5e-6;
  o.crater_from_bed = true;
  const auto series = ejecta::analyse_series(snaps, o);
  ASSERT_TRUE(series.crater);
  const CraterMeasurement& c = *series.crater;
  std::printf("LIGGGHTS 2 mm, 80 ms: crater %s, D_c %.1f mm, depth %.1f mm, rim %.1f mm\n",
              c.status.c_str(), c.diameter_mm.value_or(-1), c.depth_mm.value_or(-1),
              c.rim_height_mm.value_or(-1));
  ASSERT_EQ(c.status, "ok") << c.message;
  EXPECT_GT(*c.diameter_mm, 2.0 * 46.0 * 0.8);  // beyond the launch zone
  EXPECT_LT(*c.diameter_mm, 155.0);
  EXPECT_GT(*c.depth_mm, 4.0);  // deeper than a grain diameter
}

TEST(ParticleOptions, ValidateRejectsNonsense) {
  ParticleAnalysisOptions o;
  EXPECT_NO_THROW(ejecta::validate(o));
  o.bins = 100;  // fit band 10..80 reaches past bins / 2 - 1 = 49
  EXPECT_NE(input_error([&] { ejecta::validate(o); }).find("fit band"), std::string::npos);
  o = {};
  o.band_lo_mm = 120;
  o.band_hi_mm = 83;
  EXPECT_THROW(ejecta::validate(o), InputError);
  o = {};
  o.dt_s = -1.0;
  EXPECT_THROW(ejecta::validate(o), InputError);
  o = {};
  o.bins = 511;
  EXPECT_THROW(ejecta::validate(o), InputError);
}

// ---------------------------------------------------------------------------------------------
// fit = Whittle (particles.hpp "Whittle")

namespace {
ParticleAnalysisOptions whittle_options() {
  ParticleAnalysisOptions o;
  o.fit.method = ejecta::FitMethod::Whittle;
  return o;
}
}  // namespace

TEST(ParticleWhittle, UniformGrainsAreSparse) {
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-kPi, kPi);
  Snapshot s = empty_box();
  for (int i = 0; i < 20000; ++i) {
    const double phi = u(rng);
    add(s, 0.05 * std::cos(phi), 0.05 * std::sin(phi), 0.1);
  }
  const auto r = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07}, whittle_options());
  EXPECT_EQ(r.status, "sparse") << r.message;
  EXPECT_FALSE(r.theta_rad);
  if (r.significance) {
    EXPECT_LT(*r.significance, 5.0);
  }
  // The raw power is kept (the floor is modelled, not subtracted).
  EXPECT_EQ(r.poisson_floor, 20000.0);
}

// The known density of ParticleTheta, 2e5 grains drawn from it: with the box-size correction the
// Whittle fit of N + A exp(-B k^2) recovers theta_c within 3 of its errors, at high significance.
// (This density's amplitudes are fixed, not drawn, so the fit's error, made for drawn ones, is
// conservative here.)
// A window of three snapshots holding the same grains is that snapshot's answer (nu_n = 1: F_N = 1
// for identical spectra), and its averages say so.
TEST(ParticleWhittle, RecoversThetaAndAWindowOfOneRealizationCountsOnce) {
  const Density f(0.06, 0.03, 11);
  const int cells = 1 << 16;
  std::vector<double> table(cells + 1);
  for (int i = 0; i <= cells; ++i) table[i] = f.cdf(-kPi + 2 * kPi * i / cells);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> phis(200000);
  for (double& phi : phis) {
    const double q = table[0] + u(rng) * (table[cells] - table[0]);
    const auto it = std::upper_bound(table.begin(), table.end(), q);
    const int cell = std::clamp(static_cast<int>(it - table.begin()) - 1, 0, cells - 1);
    phi = -kPi + 2 * kPi * (cell + (q - table[cell]) / (table[cell + 1] - table[cell])) / cells;
  }
  ParticleAnalysisOptions o = whittle_options();
  o.box_size_correction = true;
  const Snapshot s = ring(phis);
  const auto r = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07}, o);
  ASSERT_EQ(r.status, "ok") << r.message;
  ASSERT_TRUE(r.theta_err_rad && r.significance);
  EXPECT_GT(*r.significance, 20.0);
  // One realization's harmonics scatter like exponentials whatever the grain count, so 71 of them
  // on a Gaussian that falls only to 0.75 over the band fix theta_c to ~1/3 (the Fisher limit;
  // fit_test checks that this error matches the scatter): the check is loose, the wiring exact.
  EXPECT_LT(*r.theta_err_rad / 0.06, 0.5);
  EXPECT_NEAR(*r.theta_rad, 0.06, 3.0 * *r.theta_err_rad)
      << "theta " << *r.theta_rad << " +- " << *r.theta_err_rad;
  ASSERT_TRUE(r.noise_averages && r.averages);  // one snapshot: nu = 1
  EXPECT_EQ(*r.noise_averages, 1.0);
  EXPECT_NEAR(*r.averages, 1.0, 1e-12);
  std::vector<Snapshot> window(3, s);
  for (int i = 0; i < 3; ++i) window[i].step = 10 + i;
  const auto w = ejecta::analyse_particle_window(window, ImpactAxis{0, 0, 0.07}, o);
  ASSERT_EQ(w.status, "ok") << w.message;
  ASSERT_TRUE(w.averages && w.noise_averages);
  EXPECT_NEAR(*w.noise_averages, 1.0, 1e-12);
  EXPECT_NEAR(*w.averages, 1.0, 1e-12);
  EXPECT_NEAR(*w.theta_rad, *r.theta_rad, 1e-9 * *r.theta_rad);
  EXPECT_NEAR(*w.theta_err_rad, *r.theta_err_rad, 1e-9 * *r.theta_err_rad);
  // The default (least squares) writes neither.
  const auto plain = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07});
  EXPECT_FALSE(plain.averages);
  EXPECT_FALSE(ejecta::particle_analysis_to_json(plain).contains("averages"));
  EXPECT_TRUE(ejecta::particle_analysis_to_json(w).contains("averages"));
}

TEST(ParticleWhittle, FloorSubtractionIsRefusedWithIt) {
  ParticleAnalysisOptions o = whittle_options();
  EXPECT_NO_THROW(ejecta::validate(o));
  o.subtract_poisson_floor = true;
  EXPECT_NE(input_error([&] { ejecta::validate(o); }).find("Poisson floor"), std::string::npos);
}
