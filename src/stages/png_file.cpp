// PNG through libpng and libdeflate (png_file.hpp).
//
// Reading: the common frames (8 or 16 bits, grey, RGB or RGBA, not interlaced) are decoded here:
// the chunks are checked against their CRCs, the image data inflated in one call by libdeflate
// (which checks the stream's Adler-32) and the rows above the limit unfiltered. Everything else
// (palettes, grey below 8 bits, grey with alpha, interlacing) goes through libpng.
//
// The file is read into memory once; both decoders work from those bytes, and what the chunks say
// (size, sBIT) is checked and taken once for both.
//
// libpng reports an error through a callback that must not return: it keeps the message and jumps
// back to the setjmp of the function that made the libpng calls. Those functions (decode, encode)
// create no object with a destructor after their setjmp; what they fill lives with their caller.
#include "ejecta/stages/png_file.hpp"

#include <libdeflate.h>
#include <png.h>

#include <algorithm>
#include <bit>
#include <csetjmp>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <new>
#include <stdexcept>
#include <string>

#include "byte_source.hpp"
#include "ejecta/core/error.hpp"

namespace ejecta {
namespace {

// A frame larger than this is refused before anything is allocated for it (frames.cpp's limit).
constexpr std::uint64_t kMaxImageBytes = std::uint64_t{1} << 31;
constexpr bool kLittleEndian = std::endian::native == std::endian::little;

struct PngErrors {
  char message[200] = "";
};

[[noreturn]] void on_error(png_structp png, png_const_charp what) {
  auto* errors = static_cast<PngErrors*>(png_get_error_ptr(png));
  std::snprintf(errors->message, sizeof errors->message, "%s", what);
  png_longjmp(png, 1);
}

void on_warning(png_structp, png_const_charp) {}

struct ReadHandles {
  png_structp png = nullptr;
  png_infop info = nullptr;
  ReadHandles() = default;
  ReadHandles(const ReadHandles&) = delete;
  ReadHandles& operator=(const ReadHandles&) = delete;
  ~ReadHandles() {
    if (png) png_destroy_read_struct(&png, info ? &info : nullptr, nullptr);
  }
};

// The file's bytes as libpng reads them.
struct MemoryReader {
  const std::vector<std::uint8_t>& bytes;
  std::size_t at = 0;
};

void read_from_memory(png_structp png, png_bytep out, png_size_t n) {
  auto* r = static_cast<MemoryReader*>(png_get_io_ptr(png));
  if (n > r->bytes.size() - r->at) png_error(png, "the file ends early");
  std::memcpy(out, r->bytes.data() + r->at, n);
  r->at += n;
}

// ---- The direct decoder ----

std::uint32_t be32(const std::uint8_t* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) |
         std::uint32_t{p[3]};
}

// What the chunks before the image data say, and the image data itself.
struct Chunks {
  std::uint32_t width = 0, height = 0;
  int depth = 0, colour = 0, interlace = 0;
  bool palette_or_transparency = false;
  std::optional<int> significant_bits;
  std::vector<std::uint8_t> data;  // the IDAT chunks, concatenated
};

// Reads the chunks of `bytes` into `c`; a reason when the file is not a well-formed PNG.
std::string read_chunks(const std::vector<std::uint8_t>& bytes, Chunks& c) {
  static constexpr std::uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (bytes.size() < 8 || std::memcmp(bytes.data(), kSignature, 8) != 0) return "not a PNG file";
  std::size_t at = 8;
  bool header = false;
  for (;;) {
    if (bytes.size() - at < 12) return "the file ends before its IEND chunk";
    const std::uint32_t length = be32(&bytes[at]);
    const std::uint8_t* type = &bytes[at + 4];
    if (length > bytes.size() - at - 12) return "the file ends inside a chunk";
    const std::uint8_t* body = type + 4;
    const std::string name(reinterpret_cast<const char*>(type), 4);
    if (libdeflate_crc32(0, type, length + 4) != be32(body + length))
      return "CRC error in its " + name + " chunk";
    at += 12 + std::size_t{length};
    if (!header) {
      if (name != "IHDR" || length != 13) return "no IHDR chunk first";
      c.width = be32(body);
      c.height = be32(body + 4);
      c.depth = body[8];
      c.colour = body[9];
      c.interlace = body[12];
      if (c.width == 0 || c.height == 0 || c.width > 0x7fffffffu || c.height > 0x7fffffffu ||
          body[10] != 0 || body[11] != 0 || c.interlace > 1)
        return "invalid IHDR chunk";
      header = true;
    } else if (name == "IDAT") {
      c.data.insert(c.data.end(), body, body + length);
    } else if (name == "PLTE" || name == "tRNS") {
      c.palette_or_transparency = true;
    } else if (name == "sBIT" && c.depth == 16 && length >= 1) {
      int bits = body[0];
      if ((c.colour & PNG_COLOR_MASK_COLOR) && length >= 3)
        bits = std::max({int{body[0]}, int{body[1]}, int{body[2]}});
      if (bits >= 1 && bits <= 16) c.significant_bits = bits;
    } else if (name == "IEND") {
      return c.data.empty() ? "no image data" : "";
    }
  }
}

// A reason when the header claims more pixels than the image data can hold (deflate expands by at
// most 1032:1), so that a small file cannot make the reader allocate for a huge image, or when
// the decoded image would pass the 2 GiB limit.
std::string claims_too_much(const Chunks& c) {
  const int samples = c.colour == PNG_COLOR_TYPE_RGB          ? 3
                      : c.colour == PNG_COLOR_TYPE_GRAY_ALPHA ? 2
                      : c.colour == PNG_COLOR_TYPE_RGB_ALPHA  ? 4
                                                              : 1;
  const std::uint64_t row = (std::uint64_t{c.width} * samples * c.depth + 7) / 8 + 1;
  const std::string size = std::to_string(c.width) + " x " + std::to_string(c.height) + " pixels";
  if (row * c.height > 1032 * std::uint64_t{c.data.size()} + 1024)
    return "its header claims " + size + ", more than its " + std::to_string(c.data.size()) +
           " bytes of image data hold";
  // As decoded: palettes and grey with alpha become BGR(A), samples of 8 or 16 bits.
  const int channels = c.colour == PNG_COLOR_TYPE_GRAY      ? 1
                       : c.colour == PNG_COLOR_TYPE_RGB     ? 3
                       : c.colour == PNG_COLOR_TYPE_PALETTE ? (c.palette_or_transparency ? 4 : 3)
                                                            : 4;
  const std::uint64_t decoded =
      std::uint64_t{c.width} * c.height * channels * (c.depth == 16 ? 2 : 1);
  if (decoded > kMaxImageBytes) return size + " is more than 2 GiB";
  return {};
}

// Undoes the PNG filter of `row` in place (bpp bytes per pixel; `above` is the row before, already
// unfiltered, or null for the first). False for an unknown filter type.
bool unfilter(int type, std::uint8_t* row, const std::uint8_t* above, std::size_t n,
              std::size_t bpp) {
  switch (type) {
    case 0:
      return true;
    case 1:
      for (std::size_t i = bpp; i < n; ++i)
        row[i] = static_cast<std::uint8_t>(row[i] + row[i - bpp]);
      return true;
    case 2:
      if (above)
        for (std::size_t i = 0; i < n; ++i) row[i] = static_cast<std::uint8_t>(row[i] + above[i]);
      return true;
    case 3:
      for (std::size_t i = 0; i < n; ++i) {
        const unsigned left = i >= bpp ? row[i - bpp] : 0u, up = above ? above[i] : 0u;
        row[i] = static_cast<std::uint8_t>(row[i] + ((left + up) >> 1));
      }
      return true;
    case 4:
      for (std::size_t i = 0; i < n; ++i) {
        const int a = i >= bpp ? row[i - bpp] : 0, b = above ? above[i] : 0,
                  c = i >= bpp && above ? above[i - bpp] : 0;
        const int pa = std::abs(b - c), pb = std::abs(a - c), pc = std::abs(a + b - 2 * c);
        const int predicted = pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
        row[i] = static_cast<std::uint8_t>(row[i] + predicted);
      }
      return true;
    default:
      return false;
  }
}

// The direct decoder for `c` (8 or 16-bit grey, RGB or RGBA, not interlaced): a reason on failure.
std::string decode_direct(Chunks& c, int rows, PngImage& out) {
  const int channels = c.colour == PNG_COLOR_TYPE_GRAY ? 1 : c.colour == PNG_COLOR_TYPE_RGB ? 3 : 4;
  const std::size_t sample = c.depth / 8, bpp = channels * sample;
  const std::size_t row_bytes = std::size_t{c.width} * bpp;
  std::vector<std::uint8_t> raw((row_bytes + 1) * c.height);
  libdeflate_decompressor* inflater = libdeflate_alloc_decompressor();
  if (!inflater) throw std::bad_alloc();
  std::size_t got = 0;
  const libdeflate_result r = libdeflate_zlib_decompress(inflater, c.data.data(), c.data.size(),
                                                         raw.data(), raw.size(), &got);
  libdeflate_free_decompressor(inflater);
  if (r == LIBDEFLATE_INSUFFICIENT_SPACE) return "more image data than its size";
  if (r != LIBDEFLATE_SUCCESS) return "corrupt compressed image data";
  if (got != raw.size()) return "less image data than its size";
  out.image.create(static_cast<int>(c.height), static_cast<int>(c.width),
                   CV_MAKETYPE(sample == 2 ? CV_16U : CV_8U, channels));
  const std::uint32_t last =
      rows >= 0 ? std::min<std::uint32_t>(static_cast<std::uint32_t>(rows), c.height) : c.height;
  if (last < c.height) out.image.rowRange(static_cast<int>(last), out.image.rows).setTo(0);
  const std::uint8_t* above = nullptr;
  for (std::uint32_t y = 0; y < last; ++y) {
    std::uint8_t* row = raw.data() + y * (row_bytes + 1);
    if (!unfilter(row[0], row + 1, above, row_bytes, bpp))
      return "unknown filter type " + std::to_string(row[0]) + " on row " + std::to_string(y);
    above = row + 1;
    std::uint8_t* dst = out.image.ptr(static_cast<int>(y));
    if (sample == 1 && channels == 1) {
      std::memcpy(dst, above, row_bytes);
      continue;
    }
    // PNG stores RGB(A) with 16-bit samples big-endian; the image is BGR(A) in native order.
    for (std::size_t x = 0; x < c.width; ++x) {
      const std::uint8_t* p = above + x * bpp;
      for (int k = 0; k < channels; ++k) {
        const int from = channels >= 3 && k < 3 ? 2 - k : k;
        if (sample == 1) {
          dst[x * bpp + k] = p[from];
        } else {
          const auto v = static_cast<std::uint16_t>((p[2 * from] << 8) | p[2 * from + 1]);
          std::memcpy(dst + x * bpp + 2 * k, &v, 2);
        }
      }
    }
  }
  return {};
}

bool direct_decoder_takes(const Chunks& c) {
  return c.interlace == 0 && !c.palette_or_transparency && (c.depth == 8 || c.depth == 16) &&
         (c.colour == PNG_COLOR_TYPE_GRAY || c.colour == PNG_COLOR_TYPE_RGB ||
          c.colour == PNG_COLOR_TYPE_RGB_ALPHA);
}

// ---- libpng ----

bool decode(ReadHandles& h, MemoryReader& reader, int rows, PngImage& out) {
  png_structp png = h.png;
  png_infop info = h.info;
  if (setjmp(png_jmpbuf(png))) return false;
  png_set_read_fn(png, &reader, read_from_memory);
  png_read_info(png, info);
  png_uint_32 width = 0, height = 0;
  int depth = 0, colour = 0, interlace = 0;
  png_get_IHDR(png, info, &width, &height, &depth, &colour, &interlace, nullptr, nullptr);
  if (colour == PNG_COLOR_TYPE_PALETTE) {
    png_set_palette_to_rgb(png);
    if (png_get_valid(png, info, PNG_INFO_tRNS)) png_set_tRNS_to_alpha(png);
  }
  if (colour == PNG_COLOR_TYPE_GRAY && depth < 8) png_set_expand_gray_1_2_4_to_8(png);
  if (colour == PNG_COLOR_TYPE_GRAY_ALPHA) png_set_gray_to_rgb(png);
  if (colour != PNG_COLOR_TYPE_GRAY) png_set_bgr(png);
  if (depth == 16 && kLittleEndian) png_set_swap(png);
  const int passes = png_set_interlace_handling(png);
  png_read_update_info(png, info);
  const int channels = png_get_channels(png, info);
  const int bytes = png_get_bit_depth(png, info) == 16 ? 2 : 1;
  out.image.create(static_cast<int>(height), static_cast<int>(width),
                   CV_MAKETYPE(bytes == 2 ? CV_16U : CV_8U, channels));
  const png_uint_32 last = rows >= 0 && passes == 1
                               ? std::min<png_uint_32>(static_cast<png_uint_32>(rows), height)
                               : height;
  // Interlaced passes fill the rows in place, so those start at 0 as well.
  if (passes > 1)
    out.image.setTo(0);
  else if (last < height)
    out.image.rowRange(static_cast<int>(last), out.image.rows).setTo(0);
  for (int pass = 0; pass < passes; ++pass)
    for (png_uint_32 y = 0; y < last; ++y)
      png_read_row(png, out.image.ptr(static_cast<int>(y)), nullptr);
  if (last == height) png_read_end(png, nullptr);
  return true;
}

struct WriteHandles {
  png_structp png = nullptr;
  png_infop info = nullptr;
  WriteHandles() = default;
  WriteHandles(const WriteHandles&) = delete;
  WriteHandles& operator=(const WriteHandles&) = delete;
  ~WriteHandles() {
    if (png) png_destroy_write_struct(&png, info ? &info : nullptr);
  }
};

void append_bytes(png_structp png, png_bytep data, png_size_t n) {
  auto* bytes = static_cast<std::vector<std::uint8_t>*>(png_get_io_ptr(png));
  bytes->insert(bytes->end(), data, data + n);
}

void flush_nothing(png_structp) {}

bool encode(WriteHandles& h, const cv::Mat& image, int compression,
            std::vector<std::uint8_t>& bytes) {
  png_structp png = h.png;
  png_infop info = h.info;
  if (setjmp(png_jmpbuf(png))) return false;
  png_set_write_fn(png, &bytes, append_bytes, flush_nothing);
  const int channels = image.channels();
  const int colour = channels == 1   ? PNG_COLOR_TYPE_GRAY
                     : channels == 3 ? PNG_COLOR_TYPE_RGB
                                     : PNG_COLOR_TYPE_RGB_ALPHA;
  const int depth = image.depth() == CV_16U ? 16 : 8;
  png_set_IHDR(png, info, static_cast<png_uint_32>(image.cols),
               static_cast<png_uint_32>(image.rows), depth, colour, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_compression_level(png, compression);
  png_write_info(png, info);
  if (channels > 1) png_set_bgr(png);
  if (depth == 16 && kLittleEndian) png_set_swap(png);
  for (int y = 0; y < image.rows; ++y) png_write_row(png, image.ptr(y));
  png_write_end(png, nullptr);
  return true;
}

// The bytes of `file`; InputError "FILE: cannot be read as an image (why)" when it cannot be read.
std::vector<std::uint8_t> file_bytes(const std::filesystem::path& file) {
  const std::string name = file.string();
  std::vector<std::uint8_t> bytes;
  try {
    detail::FileBytes in(file);
    bytes.resize(in.size());
    if (!in.read_at(0, bytes.data(), bytes.size())) throw InputError(name + ": read error");
  } catch (const InputError& e) {
    // FileBytes says "FILE: why".
    const std::string what = e.what();
    throw InputError(name + ": cannot be read as an image (" + what.substr(name.size() + 2) + ")");
  }
  return bytes;
}

}  // namespace

PngImage read_png(const std::filesystem::path& file, int rows) {
  const std::vector<std::uint8_t> bytes = file_bytes(file);
  const std::string corrupt =
      file.string() + ": cannot be read as an image (corrupt, truncated or not a PNG: ";
  Chunks chunks;
  std::string why = read_chunks(bytes, chunks);
  if (why.empty()) why = claims_too_much(chunks);
  PngImage out;
  out.significant_bits = chunks.significant_bits;
  if (why.empty() && direct_decoder_takes(chunks)) {
    why = decode_direct(chunks, rows, out);
    if (why.empty()) return out;
  }
  if (!why.empty()) throw InputError(corrupt + why + ")");
  PngErrors errors;
  ReadHandles h;
  h.png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &errors, on_error, on_warning);
  if (!h.png) throw std::bad_alloc();
  h.info = png_create_info_struct(h.png);
  if (!h.info) throw std::bad_alloc();
  MemoryReader reader{bytes};
  if (!decode(h, reader, rows, out)) throw InputError(corrupt + errors.message + ")");
  return out;
}

std::vector<std::uint8_t> encode_png(const cv::Mat& image, int compression) {
  if (image.empty() || (image.depth() != CV_8U && image.depth() != CV_16U) ||
      (image.channels() != 1 && image.channels() != 3 && image.channels() != 4))
    throw std::invalid_argument(
        "encode_png: needs a non-empty 8 or 16-bit image of 1, 3 or 4 channels");
  PngErrors errors;
  WriteHandles h;
  h.png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &errors, on_error, on_warning);
  if (!h.png) throw std::bad_alloc();
  h.info = png_create_info_struct(h.png);
  if (!h.info) throw std::bad_alloc();
  std::vector<std::uint8_t> bytes;
  bytes.reserve(image.total() * image.elemSize() / 2 + 1024);
  if (!encode(h, image, std::clamp(compression, 0, 9), bytes))
    throw std::runtime_error(std::string("encode_png: ") + errors.message);
  return bytes;
}

void write_png(const std::filesystem::path& file, const cv::Mat& image, int compression) {
  const std::vector<std::uint8_t> bytes = encode_png(image, compression);
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(bytes.data()),
            static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) throw InputError(file.string() + ": cannot be written");
}

}  // namespace ejecta
