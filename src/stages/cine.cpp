// Phantom .cine reader (layout and conventions: include/ejecta/stages/cine.hpp).
//
// Every size or offset the file claims is checked against the bytes actually present before it is
// used or allocated, so a corrupt or hostile file costs at most its own size in memory.
#include "ejecta/stages/cine.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <system_error>
#include <utility>

#include "byte_source.hpp"
#include "ejecta/core/error.hpp"

namespace ejecta {

namespace {

using detail::ByteSource;
using detail::FileBytes;
using detail::MemoryBytes;

// Vision Research's LinLUT (Cine File Format document; the same numbers appear in pycine's
// linLUT.py). Checked in tests/cine_test.cpp: 1024 entries, monotone, sum 1 398 175, and DICe's
// 12-bit gold images of packed_12bpp.cine are exactly LUT[code].
// clang-format off
constexpr std::array<std::uint16_t, 1024> kLinLut = {
       2,    5,    6,    7,    8,    9,   10,   11,   12,   13,   14,   15,   16,   17,   17,   18,
      19,   20,   21,   22,   23,   24,   25,   26,   27,   28,   29,   30,   31,   32,   33,   33,
      34,   35,   36,   37,   38,   39,   40,   41,   42,   43,   44,   45,   46,   47,   48,   48,
      49,   50,   51,   52,   53,   54,   55,   56,   57,   58,   59,   60,   61,   62,   63,   63,
      64,   65,   66,   67,   68,   69,   70,   71,   72,   73,   74,   75,   76,   77,   78,   79,
      79,   80,   81,   82,   83,   84,   85,   86,   87,   88,   89,   90,   91,   92,   93,   94,
      94,   95,   96,   97,   98,   99,  100,  101,  102,  103,  104,  105,  106,  107,  108,  109,
     110,  110,  111,  112,  113,  114,  115,  116,  117,  118,  119,  120,  121,  122,  123,  124,
     125,  125,  126,  127,  128,  129,  130,  131,  132,  133,  134,  135,  136,  137,  137,  138,
     139,  140,  141,  142,  143,  144,  145,  146,  147,  148,  149,  150,  151,  152,  153,  154,
     156,  157,  158,  159,  160,  161,  162,  163,  164,  165,  167,  168,  169,  170,  171,  172,
     173,  175,  176,  177,  178,  179,  181,  182,  183,  184,  186,  187,  188,  189,  191,  192,
     193,  194,  196,  197,  198,  200,  201,  202,  204,  205,  206,  208,  209,  210,  212,  213,
     215,  216,  217,  219,  220,  222,  223,  225,  226,  227,  229,  230,  232,  233,  235,  236,
     238,  239,  241,  242,  244,  245,  247,  249,  250,  252,  253,  255,  257,  258,  260,  261,
     263,  265,  266,  268,  270,  271,  273,  275,  276,  278,  280,  281,  283,  285,  287,  288,
     290,  292,  294,  295,  297,  299,  301,  302,  304,  306,  308,  310,  312,  313,  315,  317,
     319,  321,  323,  325,  327,  328,  330,  332,  334,  336,  338,  340,  342,  344,  346,  348,
     350,  352,  354,  356,  358,  360,  362,  364,  366,  368,  370,  372,  374,  377,  379,  381,
     383,  385,  387,  389,  391,  394,  396,  398,  400,  402,  404,  407,  409,  411,  413,  416,
     418,  420,  422,  425,  427,  429,  431,  434,  436,  438,  441,  443,  445,  448,  450,  452,
     455,  457,  459,  462,  464,  467,  469,  472,  474,  476,  479,  481,  484,  486,  489,  491,
     494,  496,  499,  501,  504,  506,  509,  511,  514,  517,  519,  522,  524,  527,  529,  532,
     535,  537,  540,  543,  545,  548,  551,  553,  556,  559,  561,  564,  567,  570,  572,  575,
     578,  581,  583,  586,  589,  592,  594,  597,  600,  603,  606,  609,  611,  614,  617,  620,
     623,  626,  629,  632,  635,  637,  640,  643,  646,  649,  652,  655,  658,  661,  664,  667,
     670,  673,  676,  679,  682,  685,  688,  691,  694,  698,  701,  704,  707,  710,  713,  716,
     719,  722,  726,  729,  732,  735,  738,  742,  745,  748,  751,  754,  758,  761,  764,  767,
     771,  774,  777,  781,  784,  787,  790,  794,  797,  800,  804,  807,  811,  814,  817,  821,
     824,  828,  831,  834,  838,  841,  845,  848,  852,  855,  859,  862,  866,  869,  873,  876,
     880,  883,  887,  890,  894,  898,  901,  905,  908,  912,  916,  919,  923,  927,  930,  934,
     938,  941,  945,  949,  952,  956,  960,  964,  967,  971,  975,  979,  982,  986,  990,  994,
     998, 1001, 1005, 1009, 1013, 1017, 1021, 1025, 1028, 1032, 1036, 1040, 1044, 1048, 1052, 1056,
    1060, 1064, 1068, 1072, 1076, 1080, 1084, 1088, 1092, 1096, 1100, 1104, 1108, 1112, 1116, 1120,
    1124, 1128, 1132, 1137, 1141, 1145, 1149, 1153, 1157, 1162, 1166, 1170, 1174, 1178, 1183, 1187,
    1191, 1195, 1200, 1204, 1208, 1212, 1217, 1221, 1225, 1230, 1234, 1238, 1243, 1247, 1251, 1256,
    1260, 1264, 1269, 1273, 1278, 1282, 1287, 1291, 1295, 1300, 1304, 1309, 1313, 1318, 1322, 1327,
    1331, 1336, 1340, 1345, 1350, 1354, 1359, 1363, 1368, 1372, 1377, 1382, 1386, 1391, 1396, 1400,
    1405, 1410, 1414, 1419, 1424, 1428, 1433, 1438, 1443, 1447, 1452, 1457, 1462, 1466, 1471, 1476,
    1481, 1486, 1490, 1495, 1500, 1505, 1510, 1515, 1520, 1524, 1529, 1534, 1539, 1544, 1549, 1554,
    1559, 1564, 1569, 1574, 1579, 1584, 1589, 1594, 1599, 1604, 1609, 1614, 1619, 1624, 1629, 1634,
    1639, 1644, 1649, 1655, 1660, 1665, 1670, 1675, 1680, 1685, 1691, 1696, 1701, 1706, 1711, 1717,
    1722, 1727, 1732, 1738, 1743, 1748, 1753, 1759, 1764, 1769, 1775, 1780, 1785, 1791, 1796, 1801,
    1807, 1812, 1818, 1823, 1828, 1834, 1839, 1845, 1850, 1856, 1861, 1867, 1872, 1878, 1883, 1889,
    1894, 1900, 1905, 1911, 1916, 1922, 1927, 1933, 1939, 1944, 1950, 1956, 1961, 1967, 1972, 1978,
    1984, 1989, 1995, 2001, 2007, 2012, 2018, 2024, 2030, 2035, 2041, 2047, 2053, 2058, 2064, 2070,
    2076, 2082, 2087, 2093, 2099, 2105, 2111, 2117, 2123, 2129, 2135, 2140, 2146, 2152, 2158, 2164,
    2170, 2176, 2182, 2188, 2194, 2200, 2206, 2212, 2218, 2224, 2231, 2237, 2243, 2249, 2255, 2261,
    2267, 2273, 2279, 2286, 2292, 2298, 2304, 2310, 2317, 2323, 2329, 2335, 2341, 2348, 2354, 2360,
    2366, 2373, 2379, 2385, 2392, 2398, 2404, 2411, 2417, 2423, 2430, 2436, 2443, 2449, 2455, 2462,
    2468, 2475, 2481, 2488, 2494, 2501, 2507, 2514, 2520, 2527, 2533, 2540, 2546, 2553, 2559, 2566,
    2572, 2579, 2586, 2592, 2599, 2605, 2612, 2619, 2625, 2632, 2639, 2645, 2652, 2659, 2666, 2672,
    2679, 2686, 2693, 2699, 2706, 2713, 2720, 2726, 2733, 2740, 2747, 2754, 2761, 2767, 2774, 2781,
    2788, 2795, 2802, 2809, 2816, 2823, 2830, 2837, 2844, 2850, 2857, 2864, 2871, 2878, 2885, 2893,
    2900, 2907, 2914, 2921, 2928, 2935, 2942, 2949, 2956, 2963, 2970, 2978, 2985, 2992, 2999, 3006,
    3013, 3021, 3028, 3035, 3042, 3049, 3057, 3064, 3071, 3078, 3086, 3093, 3100, 3108, 3115, 3122,
    3130, 3137, 3144, 3152, 3159, 3166, 3174, 3181, 3189, 3196, 3204, 3211, 3218, 3226, 3233, 3241,
    3248, 3256, 3263, 3271, 3278, 3286, 3294, 3301, 3309, 3316, 3324, 3331, 3339, 3347, 3354, 3362,
    3370, 3377, 3385, 3393, 3400, 3408, 3416, 3423, 3431, 3439, 3447, 3454, 3462, 3470, 3478, 3486,
    3493, 3501, 3509, 3517, 3525, 3533, 3540, 3548, 3556, 3564, 3572, 3580, 3588, 3596, 3604, 3612,
    3620, 3628, 3636, 3644, 3652, 3660, 3668, 3676, 3684, 3692, 3700, 3708, 3716, 3724, 3732, 3740,
    3749, 3757, 3765, 3773, 3781, 3789, 3798, 3806, 3814, 3822, 3830, 3839, 3847, 3855, 3863, 3872,
    3880, 3888, 3897, 3905, 3913, 3922, 3930, 3938, 3947, 3955, 3963, 3972, 3980, 3989, 3997, 4006,
    4014, 4022, 4031, 4039, 4048, 4056, 4064, 4095, 4095, 4095, 4095, 4095, 4095, 4095, 4095, 4095,
};
// clang-format on

constexpr std::uint16_t kTypeCI = 0x4943;  // "CI", little-endian
constexpr std::size_t kFileHeaderBytes = 44;
constexpr std::size_t kBitmapHeaderBytes = 40;
constexpr std::size_t kSetupHeadBytes = 144;     // up to and including Mark (140) and Length (142)
constexpr std::size_t kSetupKnownBytes = 10412;  // the longest SETUP whose fields we read
constexpr std::uint16_t kTagTimeOnly = 1002;     // one TIME64 per image
constexpr std::uint32_t kBiPlain = 0, kBiPacked10 = 256, kBiPacked12 = 1024;
constexpr int kMaxSide = 1 << 16;  // Phantom sensors are at most a few thousand pixels wide

// SETUP field offsets (SETUP packed at 1 byte; verified on the 12 sample files, README section 2).
namespace setup {
constexpr std::size_t kFrameRate16 = 0;        // uint16, saturates at 65535
constexpr std::size_t kSerial = 743;           // uint32
constexpr std::size_t kFlipH = 756;            // BOOL
constexpr std::size_t kFlipV = 760;            // BOOL
constexpr std::size_t kFrameRate = 768;        // uint32
constexpr std::size_t kCameraVersion = 792;    // uint32
constexpr std::size_t kSoftwareVersion = 800;  // uint32
constexpr std::size_t kCfa = 808;              // uint32: 0 = grey sensor
constexpr std::size_t kRealBpp = 896;          // uint32
constexpr std::size_t kShutterNs = 1568;       // uint32
constexpr std::size_t kBlackLevel = 5732;      // int32 (absent in 5692-byte legacy SETUPs)
constexpr std::size_t kWhiteLevel = 5736;      // int32
constexpr std::size_t kCameraModel = 10128;    // char[256]
constexpr std::size_t kCameraModelBytes = 256;
constexpr std::size_t kDecimation = 10388;  // float fDecimation
constexpr std::size_t kDFrameRate = 10400;  // double dFrameRate
}  // namespace setup

std::uint16_t le16(const std::uint8_t* p) {
  return std::uint16_t(p[0] | (p[1] << 8));
}
std::uint32_t le32(const std::uint8_t* p) {
  return std::uint32_t(p[0]) | (std::uint32_t(p[1]) << 8) | (std::uint32_t(p[2]) << 16) |
         (std::uint32_t(p[3]) << 24);
}
std::uint64_t le64(const std::uint8_t* p) {
  return std::uint64_t(le32(p)) | (std::uint64_t(le32(p + 4)) << 32);
}
std::int32_t le32s(const std::uint8_t* p) {
  return std::bit_cast<std::int32_t>(le32(p));
}

// Read-only view of the SETUP bytes that exist: a field past Length reads as absent.
class SetupView {
 public:
  SetupView(std::vector<std::uint8_t> bytes, std::uint32_t length)
      : bytes_(std::move(bytes)), length_(length) {}
  bool has(std::size_t offset, std::size_t n) const {
    return offset + n <= length_ && offset + n <= bytes_.size();
  }
  std::optional<std::uint32_t> u32(std::size_t offset) const {
    if (!has(offset, 4)) return std::nullopt;
    return le32(bytes_.data() + offset);
  }
  std::optional<std::int32_t> i32(std::size_t offset) const {
    if (!has(offset, 4)) return std::nullopt;
    return le32s(bytes_.data() + offset);
  }
  std::optional<std::uint16_t> u16(std::size_t offset) const {
    if (!has(offset, 2)) return std::nullopt;
    return le16(bytes_.data() + offset);
  }
  std::optional<float> f32(std::size_t offset) const {
    if (!has(offset, 4)) return std::nullopt;
    return std::bit_cast<float>(le32(bytes_.data() + offset));
  }
  std::optional<double> f64(std::size_t offset) const {
    if (!has(offset, 8)) return std::nullopt;
    return std::bit_cast<double>(le64(bytes_.data() + offset));
  }
  std::string text(std::size_t offset, std::size_t n) const {
    if (!has(offset, n)) return {};
    const char* p = reinterpret_cast<const char*>(bytes_.data() + offset);
    std::string s(p, strnlen(p, n));
    // Keep messages and JSON printable: anything outside ASCII 32..126 becomes '?'.
    for (char& c : s)
      if (c < 32 || c > 126) c = '?';
    return s;
  }

 private:
  std::vector<std::uint8_t> bytes_;
  std::uint32_t length_;
};

// log2 of a power of two in [2, 2^16], else 0.
int bits_of_levels(std::uint32_t levels) {
  if (levels < 2 || levels > (1u << 16) || (levels & (levels - 1)) != 0) return 0;
  return std::countr_zero(levels);
}

bool positive_finite(double v) {
  return std::isfinite(v) && v > 0.0;
}

}  // namespace

struct CineSource::Impl {
  std::string name;
  std::unique_ptr<ByteSource> bytes;
  CineOptions options;
  FrameInfo info;
  CineMetadata meta;
  std::vector<std::uint64_t> image_offsets;
  std::vector<double> times_ms;      // per image, relative to TriggerTime; empty when absent
  std::uint64_t image_bytes = 0;     // bytes of pixels per image
  std::uint64_t row_stride = 0;      // bytes per stored row (plain storage)
  int bytes_per_sample = 1;          // plain storage: 1 or 2
  std::vector<std::uint8_t> buffer;  // one image's stored bytes, reused across reads
  int rows = -1;                     // decode_rows_above

  [[noreturn]] void fail(const std::string& what) const { throw InputError(name + ": " + what); }
  void need(std::uint64_t offset, std::uint64_t n, const char* what) const {
    const std::uint64_t size = bytes->size();
    if (offset > size || n > size - offset)
      fail(std::string("truncated: the ") + what + " (" + std::to_string(n) + " bytes at offset " +
           std::to_string(offset) + ") runs past the end of the file (" + std::to_string(size) +
           " bytes)");
  }
  void read_exact(std::uint64_t offset, void* dst, std::size_t n, const char* what) {
    need(offset, n, what);
    if (!bytes->read_at(offset, dst, n))
      fail(std::string("read error in the ") + what + " at offset " + std::to_string(offset));
  }

  void parse();
  void parse_tags(std::uint64_t begin, std::uint64_t end);
  cv::Mat decode(std::size_t i);
};

void CineSource::Impl::parse() {
  const std::uint64_t file_size = bytes->size();
  if (file_size == 0) fail("empty file (0 bytes), not a .cine file");
  if (file_size < kFileHeaderBytes)
    fail("too short for a .cine file (" + std::to_string(file_size) + " bytes)");

  // CINEFILEHEADER.
  std::uint8_t fh[kFileHeaderBytes];
  read_exact(0, fh, sizeof fh, "file header");
  if (le16(fh) != kTypeCI) fail("not a .cine file (the file header does not start with 'CI')");
  const std::uint16_t compression = le16(fh + 4);
  const std::uint16_t version = le16(fh + 6);
  meta.file_compression = compression;
  meta.first_movie_image = le32s(fh + 8);
  meta.total_image_count = le32(fh + 12);
  const long long first_image_no = le32s(fh + 16);
  const std::uint32_t image_count = le32(fh + 20);
  const std::uint32_t off_image_header = le32(fh + 24);
  const std::uint32_t off_setup = le32(fh + 28);
  const std::uint32_t off_image_offsets = le32(fh + 32);
  meta.trigger_fraction = le32(fh + 36);
  meta.trigger_seconds = le32(fh + 40);
  if (version != 1)
    fail("unsupported .cine version " + std::to_string(version) +
         " (only version 1, with 64-bit image offsets, is read)");

  // BITMAPINFOHEADER.
  std::uint8_t bh[kBitmapHeaderBytes];
  read_exact(off_image_header, bh, sizeof bh, "bitmap header");
  if (le32(bh) < kBitmapHeaderBytes)
    fail("bitmap header size " + std::to_string(le32(bh)) + " is below 40");
  const std::int32_t bi_width = le32s(bh + 4);
  const std::int32_t bi_height = le32s(bh + 8);
  const int bit_count = le16(bh + 14);
  const std::uint32_t bi_compression = le32(bh + 16);
  const std::uint32_t bi_size_image = le32(bh + 20);
  const std::uint32_t bi_clr_important = le32(bh + 36);
  meta.bit_count = bit_count;
  meta.bi_compression = bi_compression;

  // SETUP: its head (Mark, Length), then only the Length bytes it declares.
  std::vector<std::uint8_t> head(kSetupHeadBytes);
  read_exact(off_setup, head.data(), head.size(), "SETUP header");
  if (head[140] != 'S' || head[141] != 'T')
    fail("SETUP has no 'ST' mark (a pre-1998 .cine layout, not supported)");
  const std::uint32_t setup_length = le16(head.data() + 142);
  if (setup_length < kSetupHeadBytes)
    fail("SETUP Length " + std::to_string(setup_length) + " is shorter than the SETUP header");
  need(off_setup, setup_length, "SETUP");
  std::vector<std::uint8_t> setup_bytes(std::min<std::size_t>(setup_length, kSetupKnownBytes));
  read_exact(off_setup, setup_bytes.data(), setup_bytes.size(), "SETUP");
  const SetupView st(std::move(setup_bytes), setup_length);
  meta.setup_length = setup_length;

  // Refuse colour and compressed storage before anything else: their pixels are not grey codes.
  const std::uint32_t cfa = st.u32(setup::kCfa).value_or(0);
  const bool interpolated = bit_count == 24 || bit_count == 48;
  meta.cfa = cfa;
  meta.colour = compression == 2 || cfa != 0 || interpolated;
  if (meta.colour && (!options.raw_colour || interpolated || compression == 1))
    fail("colour .cine files are not supported (file-header Compression " +
         std::to_string(compression) + ", CFA " + std::to_string(cfa) + ", " +
         std::to_string(bit_count) + " bits per pixel)");
  if (compression == 1) fail("JPEG-compressed .cine files are not supported");
  if (compression != 0 && compression != 2)
    fail("unknown file-header Compression " + std::to_string(compression));

  // Image geometry and storage.
  if (bi_width <= 0 || bi_height == 0 || bi_width > kMaxSide || bi_height > kMaxSide ||
      bi_height < -kMaxSide)
    fail("implausible image size " + std::to_string(bi_width) + " x " + std::to_string(bi_height));
  const int width = bi_width;
  const int height = bi_height < 0 ? -bi_height : bi_height;
  const std::uint64_t pixels = std::uint64_t(width) * std::uint64_t(height);
  int bits_stored = 8;
  int container_bits = 8;  // significant bits the returned samples can hold
  if (bi_compression == kBiPlain) {
    if (bit_count != 8 && bit_count != 16)
      fail("unsupported bit depth " + std::to_string(bit_count) + " (8 or 16 bits are read)");
    bytes_per_sample = bit_count / 8;
    bits_stored = container_bits = bit_count;
    const std::uint64_t row = std::uint64_t(width) * bytes_per_sample;
    const std::uint64_t padded = (row + 3) / 4 * 4;
    // Rows are unpadded in Phantom files; honour DIB-style 4-byte padding if biSizeImage says so.
    row_stride = (padded != row && bi_size_image == padded * height) ? padded : row;
    image_bytes = row_stride * height;
    // BMP convention: a positive height is stored bottom-up, a negative one top-down.
    meta.bottom_up = bi_height > 0;
  } else if (bi_compression == kBiPacked10) {
    meta.packed10 = true;
    bits_stored = 16;
    container_bits = options.linearise_packed10 ? 12 : 10;
    image_bytes = (pixels * 10 + 7) / 8;
    meta.bottom_up = false;  // packed frames are stored top-down (README section 3)
  } else if (bi_compression == kBiPacked12) {
    fail("packed 12-bit (P12L) .cine storage is not supported");
  } else {
    fail("unsupported biCompression " + std::to_string(bi_compression));
  }
  if (image_bytes > file_size)
    fail("one " + std::to_string(width) + " x " + std::to_string(height) + " image needs " +
         std::to_string(image_bytes) + " bytes, more than the whole file (" +
         std::to_string(file_size) + " bytes)");

  // Image offsets: check the claimed count against the file before allocating anything for it.
  if (image_count == 0) fail("the file holds no images (ImageCount 0)");
  const std::uint64_t per_image_min = image_bytes + 8;  // annotation of at least 8 bytes
  if (std::uint64_t(image_count) > file_size / (per_image_min + 8))
    fail("ImageCount " + std::to_string(image_count) + " images of " + std::to_string(image_bytes) +
         " bytes cannot fit in a file of " + std::to_string(file_size) + " bytes");
  need(off_image_offsets, std::uint64_t(image_count) * 8, "image offset table");
  {
    std::vector<std::uint8_t> raw(std::size_t(image_count) * 8);
    read_exact(off_image_offsets, raw.data(), raw.size(), "image offset table");
    image_offsets.resize(image_count);
    for (std::size_t i = 0; i < image_count; ++i) {
      const std::uint64_t off = le64(raw.data() + 8 * i);
      if (off > file_size || per_image_min > file_size - off)
        fail("image " + std::to_string(i) + " at offset " + std::to_string(off) +
             " runs past the end of the file (" + std::to_string(file_size) + " bytes)");
      image_offsets[i] = off;
    }
  }
  buffer.reserve(image_bytes);

  // Tagged blocks between the end of SETUP and the offset table.
  parse_tags(std::uint64_t(off_setup) + setup_length, off_image_offsets);

  // Frame rate of the frames in the file: recording rate / decimation (see cine.hpp).
  std::optional<double> rate;
  if (auto d = st.f64(setup::kDFrameRate); d && positive_finite(*d)) rate = *d;
  if (!rate) {
    if (auto r = st.u32(setup::kFrameRate); r && *r > 0) rate = double(*r);
  }
  if (!rate) {
    if (auto r = st.u16(setup::kFrameRate16); r && *r > 0 && *r != 0xFFFF) rate = double(*r);
  }
  meta.recording_rate_hz = rate;
  if (auto dec = st.f32(setup::kDecimation); dec && std::isfinite(*dec) && *dec >= 1.0f)
    meta.decimation = *dec;
  if (times_ms.size() >= 2) {
    const double span_ms = times_ms.back() - times_ms.front();
    if (positive_finite(span_ms))
      meta.timestamp_rate_hz = double(times_ms.size() - 1) * 1000.0 / span_ms;
  }

  // Significant bits: RealBPP when it is sane, else the level count biClrImportant.
  int bits_used = 0;
  if (auto real = st.u32(setup::kRealBpp)) {
    meta.real_bpp = *real;
    if (*real >= 1 && int(*real) <= container_bits) bits_used = int(*real);
  }
  if (bits_used == 0) {
    const int b = bits_of_levels(bi_clr_important);
    if (b >= 1 && b <= container_bits) bits_used = b;
  }
  if (bits_used == 0) bits_used = container_bits;
  if (meta.packed10 && options.linearise_packed10) bits_used = 12;

  meta.camera_model = st.text(setup::kCameraModel, setup::kCameraModelBytes);
  meta.camera_version = st.u32(setup::kCameraVersion).value_or(0);
  meta.serial = st.u32(setup::kSerial).value_or(0);
  meta.software_version = st.u32(setup::kSoftwareVersion).value_or(0);
  meta.black_level = st.i32(setup::kBlackLevel);
  meta.white_level = st.i32(setup::kWhiteLevel);
  meta.shutter_ns = st.u32(setup::kShutterNs);
  meta.flip_h = st.u32(setup::kFlipH).value_or(0) != 0;
  meta.flip_v = st.u32(setup::kFlipV).value_or(0) != 0;

  info.frames = image_count;
  info.width = width;
  info.height = height;
  info.channels = 1;
  info.bits_stored = bits_stored;
  info.bits_used = bits_used;
  if (rate) info.frame_rate_hz = *rate / meta.decimation;
  info.first_image_no = first_image_no;
  if (!times_ms.empty()) info.trigger_ms = times_ms.front();
  info.format = "cine";
}

void CineSource::Impl::parse_tags(std::uint64_t begin, std::uint64_t end) {
  const std::uint64_t file_size = bytes->size();
  end = std::min(end, file_size);
  const std::size_t n = image_offsets.size();
  std::uint64_t pos = begin;
  while (pos < end && end - pos >= 8) {
    std::uint8_t h[8];
    if (!bytes->read_at(pos, h, sizeof h)) return;
    const std::uint32_t block_size = le32(h);
    const std::uint16_t type = le16(h + 4);
    // A malformed chain ends the walk: tags are optional, the images do not depend on them.
    if (block_size < 8 || block_size > end - pos) return;
    if (type == kTagTimeOnly && (block_size - 8) / 8 >= n) {
      // block_size <= end - pos <= file size, so this allocation is bounded by the file.
      std::vector<std::uint8_t> raw(n * 8);
      if (!bytes->read_at(pos + 8, raw.data(), raw.size())) return;
      times_ms.resize(n);
      for (std::size_t i = 0; i < n; ++i) {
        // TIME64: fraction of a second / 2^32, then seconds; subtract in integers first.
        const std::int64_t dfrac =
            std::int64_t(le32(raw.data() + 8 * i)) - std::int64_t(meta.trigger_fraction);
        const std::int64_t dsec =
            std::int64_t(le32(raw.data() + 8 * i + 4)) - std::int64_t(meta.trigger_seconds);
        times_ms[i] = double(dsec) * 1000.0 + double(dfrac) * (1000.0 / 4294967296.0);
      }
    }
    pos += block_size;
  }
}

cv::Mat CineSource::Impl::decode(std::size_t i) {
  const std::uint64_t file_size = bytes->size();
  const std::uint64_t off = image_offsets[i];
  const std::string frame = name + " frame " + std::to_string(i);
  std::uint8_t a[4];
  if (!bytes->read_at(off, a, 4)) throw InputError(frame + ": cannot read its annotation");
  const std::uint32_t annotation = le32(a);
  if (annotation < 8 || annotation > file_size - off || image_bytes > file_size - off - annotation)
    throw InputError(frame + ": annotation size " + std::to_string(annotation) +
                     " puts the pixels past the end of the file");
  if (!bytes->read_at(off + annotation - 4, a, 4))
    throw InputError(frame + ": cannot read its ImageSize");
  const std::uint32_t image_size = le32(a);
  if (image_size < image_bytes)
    throw InputError(frame + ": ImageSize " + std::to_string(image_size) + " is smaller than the " +
                     std::to_string(image_bytes) + " bytes its image needs");
  // Only the stored bytes of the image's top `top` rows (bottom-up storage: the last ones).
  const int w = info.width, h = info.height;
  const int top = rows >= 0 && rows < h ? rows : h;
  std::uint64_t first = 0, count = image_bytes;
  if (meta.packed10) {
    count = std::min<std::uint64_t>(image_bytes, (std::uint64_t(w) * top * 10 + 7) / 8);
  } else {
    first = meta.bottom_up ? std::uint64_t(h - top) * row_stride : 0;
    count = std::uint64_t(top) * row_stride;
  }
  buffer.resize(count);
  if (!bytes->read_at(off + annotation + first, buffer.data(), buffer.size()))
    throw InputError(frame + ": cannot read its " + std::to_string(image_bytes) +
                     " bytes of pixels");

  if (meta.packed10) {
    cv::Mat out(h, w, CV_16UC1);
    auto* dst = out.ptr<std::uint16_t>();  // freshly allocated: continuous
    const std::size_t n = std::size_t(w) * std::size_t(top);
    unpack_p10(buffer.data(), n, dst);
    if (options.linearise_packed10)
      for (std::size_t k = 0; k < n; ++k) dst[k] = kLinLut[dst[k] & 1023];
    if (top < h) out.rowRange(top, h).setTo(0);
    return out;
  }
  cv::Mat out(h, w, bytes_per_sample == 1 ? CV_8UC1 : CV_16UC1);
  if (top < h) out.rowRange(top, h).setTo(0);
  const std::size_t row_bytes = std::size_t(w) * bytes_per_sample;
  for (int r = 0; r < top; ++r) {
    const int stored = meta.bottom_up ? h - 1 - r : r;
    const std::uint8_t* src = buffer.data() + std::uint64_t(stored) * row_stride - first;
    if (bytes_per_sample == 1 || std::endian::native == std::endian::little) {
      std::memcpy(out.ptr(r), src, row_bytes);
    } else {
      auto* d = out.ptr<std::uint16_t>(r);
      for (int x = 0; x < w; ++x) d[x] = le16(src + 2 * x);
    }
  }
  return out;
}

CineSource::CineSource(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
CineSource::~CineSource() = default;

std::unique_ptr<CineSource> CineSource::open(const std::filesystem::path& path,
                                             const CineOptions& options) {
  auto impl = std::make_unique<Impl>();
  impl->name = path.string();
  impl->options = options;
  impl->bytes = std::make_unique<FileBytes>(path);
  impl->parse();
  return std::unique_ptr<CineSource>(new CineSource(std::move(impl)));
}

std::unique_ptr<CineSource> CineSource::from_bytes(std::vector<std::uint8_t> bytes,
                                                   std::string name, const CineOptions& options) {
  auto impl = std::make_unique<Impl>();
  impl->name = std::move(name);
  impl->options = options;
  impl->bytes = std::make_unique<MemoryBytes>(std::move(bytes));
  impl->parse();
  return std::unique_ptr<CineSource>(new CineSource(std::move(impl)));
}

const FrameInfo& CineSource::info() const {
  return impl_->info;
}
const CineMetadata& CineSource::metadata() const {
  return impl_->meta;
}

cv::Mat CineSource::read(std::size_t i) {
  if (i >= impl_->image_offsets.size())
    throw InputError(frame_name(i) + ": no such frame (the file holds " +
                     std::to_string(impl_->image_offsets.size()) + ")");
  return impl_->decode(i);
}

void CineSource::decode_rows_above(int rows) {
  impl_->rows = rows;
}

std::string CineSource::frame_name(std::size_t i) const {
  return impl_->name + " frame " + std::to_string(i);
}

std::optional<double> CineSource::frame_time_ms(std::size_t i) const {
  if (i >= impl_->times_ms.size()) return std::nullopt;
  return impl_->times_ms[i];
}

std::unique_ptr<FrameSource> open_cine(const std::filesystem::path& path) {
  return CineSource::open(path);
}

const std::array<std::uint16_t, 1024>& cine_linlut() {
  return kLinLut;
}

void unpack_p10(const std::uint8_t* packed, std::size_t count, std::uint16_t* out) {
  std::size_t k = 0;
  const std::uint8_t* b = packed;
  for (; k + 4 <= count; k += 4, b += 5) {
    out[k] = std::uint16_t((b[0] << 2) | (b[1] >> 6));
    out[k + 1] = std::uint16_t(((b[1] & 0x3F) << 4) | (b[2] >> 4));
    out[k + 2] = std::uint16_t(((b[2] & 0x0F) << 6) | (b[3] >> 2));
    out[k + 3] = std::uint16_t(((b[3] & 0x03) << 8) | b[4]);
  }
  // A count that is not a multiple of 4: the bit stream simply continues, MSB first. A code
  // starts at an even bit (10k mod 8), so it always lies within two bytes, both inside the
  // ceil(count * 10 / 8) bytes.
  for (; k < count; ++k) {
    const std::size_t bit = k * 10, byte = bit / 8, shift = bit % 8;
    const unsigned two = (unsigned(packed[byte]) << 8) | packed[byte + 1];
    out[k] = std::uint16_t((two >> (6 - shift)) & 1023);
  }
}

}  // namespace ejecta
