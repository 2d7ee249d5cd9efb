// write_dump: a system's grains as a LIGGGHTS `dump custom` text file, gzip when asked. The
// grains are split into one slice per thread; each thread formats its slice's lines and, for
// gzip, compresses them into a gzip member of its own, a few thousand lines at a time, so that
// of a slice only the compressed member is held whole. The members follow one another in the
// file, which gzip readers (zlib's gzread, Python's gzip, zcat) read as one stream.
#include <omp.h>
#include <zlib.h>

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <fstream>
#include <numeric>
#include <string>
#include <string_view>
#include <vector>

#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"

namespace ejecta::dem {

namespace {

constexpr int kGzipLevel = 6;
// The longest line: a 10-digit id and type, seven numbers of at most 16 characters, spaces.
constexpr std::size_t kMaxLine = 160;
// Grains formatted at a time before they are compressed: at most 0.65 MB of text.
constexpr std::size_t kChunk = 4096;

// v as printf's %.9g writes it.
char* put_number(char* p, double v) {
  return std::to_chars(p, p + 24, v, std::chars_format::general, 9).ptr;
}

// The ATOMS lines of the grains order[begin, end), "id type x y z vx vy vz radius \n", appended
// to `out`.
void append_lines(std::string& out, const System& s, const std::vector<std::uint32_t>& order,
                  std::size_t begin, std::size_t end) {
  const std::size_t at = out.size();
  out.resize(at + (end - begin) * kMaxLine);
  char* p = out.data() + at;
  for (std::size_t k = begin; k < end; ++k) {
    const std::size_t i = order[k];
    const Vec3 x = s.position(i), v = s.velocity(i);
    p = std::to_chars(p, p + 12, s.id(i) + 1).ptr;
    *p++ = ' ';
    p = std::to_chars(p, p + 12, s.type(i)).ptr;
    for (double q : {x.x, x.y, x.z, v.x, v.y, v.z, s.radius(i)}) {
      *p++ = ' ';
      p = put_number(p, q);
    }
    *p++ = ' ';
    *p++ = '\n';
  }
  out.resize(static_cast<std::size_t>(p - out.data()));
}

// `prefix` and the lines of the grains order[begin, end), formatted kChunk grains at a time: as
// text, or as one complete gzip member into which each chunk is compressed as it is formatted
// (empty if zlib fails).
std::string format_slice(const System& s, const std::vector<std::uint32_t>& order,
                         std::size_t begin, std::size_t end, std::string_view prefix, bool gzip) {
  z_stream z{};
  if (gzip && deflateInit2(&z, kGzipLevel, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) != Z_OK)
    return {};
  std::string text(prefix), member;
  std::vector<Bytef> buf(gzip ? 1 << 16 : 0);
  int rc = Z_OK;
  for (std::size_t k = begin;;) {
    const std::size_t next = std::min(end, k + kChunk);
    append_lines(text, s, order, k, next);
    k = next;
    if (gzip) {
      const int flush = k < end ? Z_NO_FLUSH : Z_FINISH;
      z.next_in = reinterpret_cast<Bytef*>(text.data());
      z.avail_in = static_cast<uInt>(text.size());
      do {
        z.next_out = buf.data();
        z.avail_out = static_cast<uInt>(buf.size());
        rc = deflate(&z, flush);
        member.append(reinterpret_cast<const char*>(buf.data()), buf.size() - z.avail_out);
      } while (z.avail_out == 0 && rc != Z_STREAM_ERROR);
      text.clear();
      if (rc == Z_STREAM_ERROR) break;
    }
    if (k == end) break;
  }
  if (!gzip) return text;
  deflateEnd(&z);
  return rc == Z_STREAM_END ? member : std::string{};
}

}  // namespace

void write_dump(const System& s, long step, const std::filesystem::path& file, bool gzip) {
  const std::size_t n = s.size();
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  std::sort(order.begin(), order.end(),
            [&](std::uint32_t a, std::uint32_t b) { return s.id(a) < s.id(b); });
  const Box& b = s.box();
  double ztop = b.lo.z;
  for (std::size_t i = 0; i < n; ++i) ztop = std::max(ztop, s.position(i).z + s.radius(i));
  char header[512];
  std::snprintf(header, sizeof header,
                "ITEM: TIMESTEP\n%ld\nITEM: NUMBER OF ATOMS\n%zu\nITEM: BOX BOUNDS ff ff mm\n"
                "%.9g %.9g\n%.9g %.9g\n%.9g %.9g\nITEM: ATOMS id type x y z vx vy vz radius \n",
                step, n, b.lo.x, b.hi.x, b.lo.y, b.hi.y, b.lo.z, ztop);

  // Slices of at least 20,000 grains (a member's header and the threads' start-up are then
  // negligible), one per thread.
  const int threads = s.options().threads > 0 ? s.options().threads : omp_get_max_threads();
  const int parts = static_cast<int>(std::clamp<std::size_t>(n / 20000, 1, std::max(1, threads)));
  std::vector<std::string> pieces(parts);
  bool ok = true;
#pragma omp parallel for num_threads(parts) schedule(static, 1) reduction(&& : ok)
  for (int p = 0; p < parts; ++p) {
    pieces[p] =
        format_slice(s, order, n * p / parts, n * (p + 1) / parts, p == 0 ? header : "", gzip);
    ok = ok && !(gzip && pieces[p].empty());
  }
  if (!ok) throw InputError(file.string() + ": compression failed");

  const std::filesystem::path tmp = file.string() + ".part";
  {
    std::ofstream os(tmp, std::ios::binary);
    if (!os) throw InputError(file.string() + ": cannot write");
    for (const std::string& piece : pieces)
      os.write(piece.data(), static_cast<std::streamsize>(piece.size()));
    if (!os.flush()) {
      os.close();
      std::filesystem::remove(tmp);
      throw InputError(file.string() + ": write failed");
    }
  }
  std::filesystem::rename(tmp, file);
}

}  // namespace ejecta::dem
