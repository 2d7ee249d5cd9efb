// Photron MRAW reader (layout and conventions: include/ejecta/stages/mraw.hpp).
//
// The header is parsed into a flat map of field name -> text, one name per field whichever header
// kind it came from, then checked as one: every number is range-checked, and the .mraw's size is
// compared with what the header claims before anything is allocated for a frame.
#include "ejecta/stages/mraw.hpp"

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <map>
#include <string_view>
#include <system_error>
#include <utility>

#include "byte_source.hpp"
#include "ejecta/core/error.hpp"

namespace ejecta {

namespace fs = std::filesystem;

namespace {

constexpr int kMaxSide = 1 << 16;      // FASTCAM sensors are at most a few thousand pixels wide
constexpr std::size_t kMaxDepth = 64;  // XML nesting deeper than this is not a Photron header
constexpr std::size_t kMaxHeader = 64u << 20;  // a header file is tens of kB

// The fields read, with their element path in a .cihx and their key in a .cih.
struct Field {
  const char* name;
  const char* xml_path;
  const char* text_key;
};
constexpr Field kFields[] = {
    {"width", "imageDataInfo/resolution/width", "Image Width"},
    {"height", "imageDataInfo/resolution/height", "Image Height"},
    {"colour_type", "imageDataInfo/colorInfo/type", "Color Type"},
    {"colour_bit", "imageDataInfo/colorInfo/bit", "Color Bit"},
    {"effective_depth", "imageDataInfo/effectiveBit/depth", "EffectiveBit Depth"},
    {"effective_side", "imageDataInfo/effectiveBit/side", "EffectiveBit Side"},
    {"file_format", "imageFileInfo/fileFormat", "File Format"},
    {"total_frames", "frameInfo/totalFrame", "Total Frame"},
    {"recorded_frames", "frameInfo/recordedFrame", "Original Total Frame"},
    {"start_frame", "frameInfo/startFrame", "Start Frame"},
    {"skip_frame", "frameInfo/skipFrame", "Skip Frame"},
    {"record_rate", "recordInfo/recordRate", "Record Rate(fps)"},
    {"shutter_speed", "recordInfo/shutterSpeed", "Shutter Speed(s)"},
    {"camera", "deviceInfo/deviceName", "Camera Type"},
};

using Fields = std::map<std::string, std::string>;

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// Messages and JSON stay printable: bytes outside ASCII 32..126 become '?'.
std::string printable(std::string_view s) {
  std::string out(s.substr(0, 200));
  for (char& c : out)
    if (c < 32 || c > 126) c = '?';
  return out;
}

// The five predefined XML entities; anything else is kept as written.
std::string unescape_xml(std::string_view s) {
  static constexpr std::pair<std::string_view, char> kEntities[] = {
      {"&amp;", '&'}, {"&lt;", '<'}, {"&gt;", '>'}, {"&quot;", '"'}, {"&apos;", '\''}};
  std::string out;
  for (std::size_t i = 0; i < s.size();) {
    bool replaced = false;
    if (s[i] == '&')
      for (const auto& [entity, c] : kEntities)
        if (s.substr(i, entity.size()) == entity) {
          out += c;
          i += entity.size();
          replaced = true;
          break;
        }
    if (!replaced) out += s[i++];
  }
  return out;
}

// The leaf elements of the <cih> document by path below <cih> ("frameInfo/totalFrame"); the first
// occurrence of a path wins. Only elements and text are understood: a Photron header has no
// attributes, CDATA or mixed content where its fields are.
std::map<std::string, std::string> xml_leaves(std::string_view doc, const std::string& name) {
  const std::size_t open = doc.find("<cih>");
  const std::size_t close = doc.find("</cih>", open == std::string_view::npos ? 0 : open);
  if (open == std::string_view::npos || close == std::string_view::npos)
    throw InputError(name + ": not a Photron .cihx header (no <cih> ... </cih> document)");
  std::map<std::string, std::string> leaves;
  std::vector<std::string> stack;
  std::size_t pos = open + 5;
  std::size_t text_from = pos;
  while (pos < close) {
    const std::size_t lt = doc.find('<', pos);
    if (lt == std::string_view::npos || lt >= close) break;
    const std::size_t gt = doc.find('>', lt);
    if (gt == std::string_view::npos || gt > close)
      throw InputError(name + ": malformed XML (an unclosed tag) in the <cih> document");
    const std::string_view tag = doc.substr(lt + 1, gt - lt - 1);
    const std::string_view text = doc.substr(text_from, lt - text_from);
    pos = text_from = gt + 1;
    if (tag.empty() || tag.front() == '?' || tag.front() == '!' || tag.back() == '/') continue;
    if (tag.front() == '/') {
      const std::string_view closing = trim(tag.substr(1));
      if (stack.empty() || stack.back() != closing)
        throw InputError(name + ": malformed XML (</" + printable(closing) +
                         "> does not close the open element) in the <cih> document");
      std::string path;
      for (const std::string& s : stack) path += (path.empty() ? "" : "/") + s;
      leaves.emplace(path, unescape_xml(trim(text)));
      stack.pop_back();
      continue;
    }
    const std::size_t space = tag.find_first_of(" \t\r\n");
    stack.emplace_back(tag.substr(0, space));
    if (stack.size() > kMaxDepth)
      throw InputError(name + ": malformed XML (nested deeper than " + std::to_string(kMaxDepth) +
                       " elements) in the <cih> document");
  }
  return leaves;
}

// `Key : Value` lines of a .cih; the first occurrence of a key wins.
std::map<std::string, std::string> text_fields(std::string_view doc) {
  std::map<std::string, std::string> out;
  std::size_t start = 0;
  while (start < doc.size()) {
    std::size_t end = doc.find('\n', start);
    if (end == std::string_view::npos) end = doc.size();
    const std::string_view line = trim(doc.substr(start, end - start));
    start = end + 1;
    if (line.empty() || line.front() == '#') continue;
    const std::size_t colon = line.find(':');
    if (colon == std::string_view::npos) continue;
    out.emplace(std::string(trim(line.substr(0, colon))),
                std::string(trim(line.substr(colon + 1))));
  }
  return out;
}

// The header's fields under their common names (kFields), whichever kind of header it is.
Fields read_header(std::string_view doc, const std::string& name, std::string& format) {
  const bool xml = doc.find("<cih>") != std::string_view::npos || doc.rfind("!!!", 0) == 0 ||
                   doc.find("CIHX") != std::string_view::npos;
  format = xml ? "cihx" : "cih";
  Fields out;
  if (xml) {
    const auto leaves = xml_leaves(doc, name);
    for (const Field& f : kFields)
      if (auto it = leaves.find(f.xml_path); it != leaves.end()) out[f.name] = it->second;
  } else {
    const auto fields = text_fields(doc);
    for (const Field& f : kFields)
      if (auto it = fields.find(f.text_key); it != fields.end()) out[f.name] = it->second;
  }
  return out;
}

const Field& field_of(std::string_view key) {
  for (const Field& f : kFields)
    if (key == f.name) return f;
  return kFields[0];  // not reached: callers name fields of kFields
}

class HeaderView {
 public:
  HeaderView(Fields fields, std::string name, std::string format)
      : fields_(std::move(fields)), name_(std::move(name)), format_(std::move(format)) {}

  bool has(std::string_view key) const { return fields_.count(std::string(key)) != 0; }
  std::string text(std::string_view key) const {
    auto it = fields_.find(std::string(key));
    return it == fields_.end() ? std::string() : it->second;
  }
  [[noreturn]] void fail(std::string_view key, const std::string& what) const {
    throw InputError(name_ + ": " + label(key) + " " + what);
  }
  long long integer(std::string_view key, long long lo, long long hi) const {
    if (!has(key)) fail(key, "is missing");
    const std::string s = text(key);
    long long v = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc() || end != s.data() + s.size())
      fail(key, "is not an integer: \"" + printable(s) + "\"");
    if (v < lo || v > hi)
      fail(key, "is " + s + ", outside [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return v;
  }
  std::optional<long long> optional_integer(std::string_view key, long long lo,
                                            long long hi) const {
    if (!has(key)) return std::nullopt;
    return integer(key, lo, hi);
  }
  // A positive finite number; a .cih may write a rate as "1/50000" (the reciprocal's reciprocal).
  std::optional<double> optional_positive(std::string_view key) const {
    if (!has(key)) return std::nullopt;
    std::string s = text(key);
    const bool reciprocal = s.rfind("1/", 0) == 0;
    if (reciprocal) s = s.substr(2);
    double v = 0.0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc() || end != s.data() + s.size() || !std::isfinite(v) || !(v > 0.0))
      fail(key, "is not a positive number: \"" + printable(text(key)) + "\"");
    return v;
  }

 private:
  std::string label(std::string_view key) const {
    const Field& f = field_of(key);
    return format_ == "cihx" ? std::string(f.xml_path) : "\"" + std::string(f.text_key) + "\"";
  }

  Fields fields_;
  std::string name_;
  std::string format_;
};

// A camera type code ending in "C" ("... type 1100K-C-32GB") marks a colour sensor.
bool colour_camera(const std::string& camera) {
  const std::size_t type = camera.find("type ");
  if (type == std::string::npos) return false;
  const std::string_view code = std::string_view(camera).substr(type + 5);
  const std::size_t dash = code.find('-');
  return dash != std::string_view::npos && dash + 1 < code.size() &&
         (code[dash + 1] == 'C' || code[dash + 1] == 'c') &&
         (dash + 2 == code.size() || code[dash + 2] == '-' || code[dash + 2] == ' ');
}

}  // namespace

struct MrawSource::Impl {
  std::string name;  // the .mraw, in messages
  std::unique_ptr<detail::ByteSource> bytes;
  FrameInfo info;
  MrawMetadata meta;
  std::uint64_t frame_bytes = 0;
  std::vector<std::uint8_t> buffer;  // one frame's stored bytes, reused across reads
  int rows = -1;                     // decode_rows_above

  void parse(std::string_view header, const std::string& header_name);
  cv::Mat decode(std::size_t i);
};

void MrawSource::Impl::parse(std::string_view header, const std::string& header_name) {
  std::string format;
  Fields fields = read_header(header, header_name, format);
  const HeaderView h(std::move(fields), header_name, format);
  meta.header_format = format;

  if (h.has("file_format") && lower(h.text("file_format")) != "mraw")
    h.fail("file_format",
           "is \"" + printable(h.text("file_format")) + "\": only MRaw recordings are read");
  meta.camera_model = printable(h.text("camera"));
  meta.colour_type = printable(h.text("colour_type"));
  const std::string type = lower(meta.colour_type);
  if (type.empty() && h.has("colour_type")) h.fail("colour_type", "is empty");
  if (type != "" && type != "mono" && type != "raw")
    h.fail("colour_type", "is \"" + meta.colour_type + "\": colour recordings are not supported");
  if (type == "raw" && colour_camera(meta.camera_model))
    h.fail("colour_type", "is Raw on a colour camera (" + meta.camera_model +
                              "): Bayer mosaics are not supported");

  const int width = int(h.integer("width", 1, kMaxSide));
  const int height = int(h.integer("height", 1, kMaxSide));
  const int bit = int(h.integer("colour_bit", 1, 64));
  if (bit == 24 || bit == 48)
    h.fail("colour_bit", "is " + std::to_string(bit) + ": colour recordings are not supported");
  if (bit != 8 && bit != 12 && bit != 16)
    h.fail("colour_bit", "is " + std::to_string(bit) + " (8, 12 packed or 16 bits are read)");
  meta.colour_bit = bit;
  const int container = bit == 8 ? 8 : bit == 12 ? 12 : 16;
  meta.effective_bits =
      int(h.optional_integer("effective_depth", 1, container).value_or(container));
  const std::string side = lower(h.text("effective_side"));
  if (side != "" && side != "lower" && side != "higher")
    h.fail("effective_side",
           "is \"" + printable(h.text("effective_side")) + "\" (Lower or Higher)");
  meta.effective_high = side == "higher" && bit == 16;

  const long long frames = h.integer("total_frames", 1, 1LL << 40);
  meta.recorded_frames = h.optional_integer("recorded_frames", 0, 1LL << 40);
  meta.start_frame = h.integer("start_frame", -(1LL << 40), 1LL << 40);
  meta.skip_frame = h.optional_integer("skip_frame", 1, 1LL << 30).value_or(1);
  const auto rate = h.optional_positive("record_rate");
  if (!rate) h.fail("record_rate", "is missing");
  meta.record_rate_hz = *rate;
  meta.shutter_speed_per_s = h.optional_positive("shutter_speed");

  const std::uint64_t pixels = std::uint64_t(width) * std::uint64_t(height);
  if (bit == 12 && pixels % 2 != 0)
    throw InputError(header_name + ": a 12-bit packed frame of " + std::to_string(width) + " x " +
                     std::to_string(height) + " pixels (an odd count) is not whole bytes");
  frame_bytes = bit == 8 ? pixels : bit == 12 ? pixels * 3 / 2 : pixels * 2;
  const std::uint64_t size = bytes->size();
  // frames <= 2^40 and frame_bytes <= 2^33: the product fits in 64 bits.
  const std::uint64_t expected = std::uint64_t(frames) * frame_bytes;
  if (size < expected)
    throw InputError(name + ": truncated: the header (" + header_name + ") describes " +
                     std::to_string(frames) + " frames of " + std::to_string(frame_bytes) +
                     " bytes (" + std::to_string(expected) + " bytes), the file holds " +
                     std::to_string(size));
  if (size > expected)
    throw InputError(name + ": holds " + std::to_string(size) + " bytes, but its header (" +
                     header_name + ") describes " + std::to_string(frames) + " frames of " +
                     std::to_string(frame_bytes) + " bytes (" + std::to_string(expected) + ")");
  buffer.reserve(frame_bytes);

  info.frames = std::size_t(frames);
  info.width = width;
  info.height = height;
  info.channels = 1;
  info.bits_stored = bit == 8 ? 8 : 16;
  info.bits_used = meta.effective_bits;
  info.frame_rate_hz = meta.record_rate_hz / double(meta.skip_frame);
  info.first_image_no = meta.start_frame;
  info.trigger_ms = double(meta.start_frame) * 1000.0 / meta.record_rate_hz;
  info.format = "mraw";
}

cv::Mat MrawSource::Impl::decode(std::size_t i) {
  // Rows are stored top-down, samples packed across rows: only the top `top` rows' bytes.
  const int w = info.width, h = info.height;
  const int top = rows >= 0 && rows < h ? rows : h;
  const std::size_t n = std::size_t(w) * std::size_t(top);
  buffer.resize(std::min<std::uint64_t>(frame_bytes, (std::uint64_t(n) * meta.colour_bit + 7) / 8));
  if (!bytes->read_at(std::uint64_t(i) * frame_bytes, buffer.data(), buffer.size()))
    throw InputError(name + " frame " + std::to_string(i) + ": cannot read its " +
                     std::to_string(frame_bytes) + " bytes");
  if (meta.colour_bit == 8) {
    cv::Mat out(h, w, CV_8UC1);
    std::memcpy(out.ptr(), buffer.data(), n);
    if (top < h) out.rowRange(top, h).setTo(0);
    return out;
  }
  cv::Mat out(h, w, CV_16UC1);
  if (top < h) out.rowRange(top, h).setTo(0);
  auto* dst = out.ptr<std::uint16_t>();  // freshly allocated: continuous
  if (meta.colour_bit == 12) {
    unpack_p12(buffer.data(), n, dst);
    return out;
  }
  const int shift = meta.effective_high ? 16 - meta.effective_bits : 0;
  const std::uint8_t* src = buffer.data();
  for (std::size_t k = 0; k < n; ++k)
    dst[k] = std::uint16_t((src[2 * k] | (src[2 * k + 1] << 8)) >> shift);
  return out;
}

MrawSource::MrawSource(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
MrawSource::~MrawSource() = default;

bool is_mraw_extension(const fs::path& path) {
  const std::string ext = lower(path.extension().string());
  return ext == ".mraw" || ext == ".cihx" || ext == ".cih";
}

namespace {

// The other file of the pair: the same name with one of `extensions`, written in lower or upper
// case (cameras on Windows write either).
fs::path companion(const fs::path& path, const std::vector<std::string>& extensions) {
  std::error_code ec;
  for (const std::string& e : extensions) {
    std::string upper = e;
    for (char& c : upper) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    for (const std::string& cased : {e, upper}) {
      fs::path p = path;
      p.replace_extension(cased);
      if (fs::is_regular_file(p, ec)) return p;
    }
  }
  return {};
}

std::vector<std::uint8_t> read_header_file(const fs::path& path) {
  detail::FileBytes file(path);
  if (file.size() > kMaxHeader)
    throw InputError(path.string() + ": " + std::to_string(file.size()) +
                     " bytes, too large for a Photron header");
  std::vector<std::uint8_t> bytes(std::size_t(file.size()));
  if (!file.read_at(0, bytes.data(), bytes.size()))
    throw InputError(path.string() + ": read error");
  return bytes;
}

}  // namespace

std::unique_ptr<MrawSource> MrawSource::open(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError(path.string() + ": no such file");
  fs::path header, data;
  if (lower(path.extension().string()) == ".mraw") {
    data = path;
    header = companion(path, {".cihx", ".cih"});
    if (header.empty())
      throw InputError(path.string() + ": no header beside it (" +
                       fs::path(path).replace_extension(".cihx").filename().string() + " or " +
                       fs::path(path).replace_extension(".cih").filename().string() + ")");
  } else {
    header = path;
    data = companion(path, {".mraw"});
    if (data.empty())
      throw InputError(path.string() + ": no frame file beside it (" +
                       fs::path(path).replace_extension(".mraw").filename().string() + ")");
  }
  const std::vector<std::uint8_t> head = read_header_file(header);
  auto impl = std::make_unique<Impl>();
  impl->name = data.string();
  impl->bytes = std::make_unique<detail::FileBytes>(data);
  impl->meta.header_path = header;
  impl->meta.data_path = data;
  impl->parse(std::string_view(reinterpret_cast<const char*>(head.data()), head.size()),
              header.string());
  return std::unique_ptr<MrawSource>(new MrawSource(std::move(impl)));
}

std::unique_ptr<MrawSource> MrawSource::from_bytes(const std::vector<std::uint8_t>& header,
                                                   std::vector<std::uint8_t> data,
                                                   std::string name) {
  auto impl = std::make_unique<Impl>();
  impl->name = name;
  impl->bytes = std::make_unique<detail::MemoryBytes>(std::move(data));
  impl->parse(std::string_view(reinterpret_cast<const char*>(header.data()), header.size()),
              name + " (header)");
  return std::unique_ptr<MrawSource>(new MrawSource(std::move(impl)));
}

const FrameInfo& MrawSource::info() const {
  return impl_->info;
}
const MrawMetadata& MrawSource::metadata() const {
  return impl_->meta;
}

cv::Mat MrawSource::read(std::size_t i) {
  if (i >= impl_->info.frames)
    throw InputError(frame_name(i) + ": no such frame (the file holds " +
                     std::to_string(impl_->info.frames) + ")");
  return impl_->decode(i);
}

void MrawSource::decode_rows_above(int rows) {
  impl_->rows = rows;
}

std::string MrawSource::frame_name(std::size_t i) const {
  return impl_->name + " frame " + std::to_string(i);
}

std::optional<double> MrawSource::frame_time_ms(std::size_t i) const {
  if (i >= impl_->info.frames) return std::nullopt;
  const MrawMetadata& m = impl_->meta;
  return (double(m.start_frame) + double(i) * double(m.skip_frame)) * 1000.0 / m.record_rate_hz;
}

void unpack_p12(const std::uint8_t* packed, std::size_t count, std::uint16_t* out) {
  std::size_t k = 0;
  const std::uint8_t* b = packed;
  for (; k + 2 <= count; k += 2, b += 3) {
    out[k] = std::uint16_t((b[0] << 4) | (b[1] >> 4));
    out[k + 1] = std::uint16_t(((b[1] & 0x0F) << 8) | b[2]);
  }
  if (k < count) out[k] = std::uint16_t((b[0] << 4) | (b[1] >> 4));  // an odd count's last code
}

}  // namespace ejecta
