// SITE.toml: the map, the body and the craters of `ejecta rays` (docs/site-toml.md), read
// through the one configuration reader (config.hpp).
#include <cmath>
#include <set>
#include <string>
#include <vector>

#include "ejecta/analysis/enum_names.hpp"
#include "ejecta/analysis/rays.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/text.hpp"

namespace ejecta {
namespace {

constexpr double kPi = 3.14159265358979323846;

// SITE.toml: its keys (config.hpp checks every key of the file against them).

using config::Range;

const config::Schema& site_schema() {
  static const config::Schema schema = {
      {"", {"name", "body_radius_km"}},
      {"[map]",
       {"file", "projection", "lon_min", "lon_max", "lat_min", "lat_max", "km_per_px", "channel"}},
      {"[rings]",
       {"distances_rim", "from_rim", "to_rim", "step_rim", "azimuths", "fit_band", "noise_band",
        "interpolation", "unwrap_inner_rim", "unwrap_rows"}},
      {"[[craters]]", {"name", "lon", "lat", "rim_radius_km", "center_px"}},
  };
  return schema;
}

constexpr config::Name<MapProjection> kMapProjectionNames[] = {
    {"equirectangular", MapProjection::Equirectangular}, {"plain", MapProjection::Plain}};

constexpr config::Name<MapChannel> kMapChannelNames[] = {{"luminance", MapChannel::Luminance},
                                                         {"red", MapChannel::Red},
                                                         {"green", MapChannel::Green},
                                                         {"blue", MapChannel::Blue}};

}  // namespace

const char* to_string(MapProjection projection) {
  return config::name_of(kMapProjectionNames, projection).data();
}

const char* to_string(MapChannel channel) {
  return config::name_of(kMapChannelNames, channel).data();
}

namespace {

// [map]: the image, its projection and extent; the body's radius is needed by equirectangular
// maps only.
void read_map(const config::Table& map, const config::Table& top,
              const std::filesystem::path& origin_path, Site& site) {
  if (!map.present()) map.fail_table("missing (the map file and its projection)");
  MapSpec& spec = site.map;
  const std::string file = map.string_or("file", "");
  if (file.empty()) map.fail("file", "missing (the map image, relative to SITE.toml)");
  spec.file = std::filesystem::path(file);
  if (spec.file.is_relative()) spec.file = origin_path.parent_path() / spec.file;
  spec.projection =
      map.choice_or("projection", MapProjection::Equirectangular, kMapProjectionNames);
  spec.lon_min_deg = map.number_or("lon_min", spec.lon_min_deg, {}, "deg");
  spec.lon_max_deg = map.number_or("lon_max", spec.lon_max_deg, {}, "deg");
  spec.lat_min_deg = map.number_or("lat_min", spec.lat_min_deg, {}, "deg");
  spec.lat_max_deg = map.number_or("lat_max", spec.lat_max_deg, {}, "deg");
  const auto km_per_px = map.number("km_per_px", {}, "km/px");
  if (spec.projection == MapProjection::Equirectangular) {
    const double span = spec.lon_max_deg - spec.lon_min_deg;
    if (!(span > 0.0) || span > 360.0 + 1e-9)
      map.fail("lon_max", "expected lon_min < lon_max <= lon_min + 360, got " +
                              format_number(spec.lon_min_deg) + " .. " +
                              format_number(spec.lon_max_deg));
    if (spec.lat_min_deg < -90.0 || spec.lat_max_deg > 90.0 ||
        !(spec.lat_max_deg > spec.lat_min_deg))
      map.fail("lat_max", "expected -90 <= lat_min < lat_max <= 90, got " +
                              format_number(spec.lat_min_deg) + " .. " +
                              format_number(spec.lat_max_deg));
    if (!site.body_radius_km) top.missing("body_radius_km", "needed for an equirectangular map");
  } else {
    if (!km_per_px) map.missing("km_per_px", "needed for a plain map");
    spec.km_per_px = *map.number("km_per_px", Range::positive(), "km/px");
  }
  spec.channel = map.choice_or("channel", MapChannel::Luminance, kMapChannelNames);
}

// [rings]: the distances (a list, or from / to / step), the azimuths and the bands.
void read_rings(const config::Table& rs, RingOptions& rings) {
  if (auto list = rs.numbers("distances_rim", 0, Range::positive(), "rim radii")) {
    if (list->empty()) rs.fail("distances_rim", "must not be empty");
    for (std::size_t i = 1; i < list->size(); ++i)
      if (!((*list)[i] > (*list)[i - 1])) rs.fail("distances_rim", "must be increasing");
    rings.distances_rim = *list;
    for (const char* k : {"from_rim", "to_rim", "step_rim"})
      if (rs.has(k)) rs.fail(k, "give either distances_rim or from_rim/to_rim/step_rim, not both");
  } else if (rs.has("from_rim") || rs.has("to_rim") || rs.has("step_rim")) {
    const double from = rs.number_or("from_rim", 1.5, Range::positive(), "rim radii");
    const double to = rs.number_or("to_rim", 5.0, {}, "rim radii");
    const double step = rs.number_or("step_rim", 0.5, Range::positive(), "rim radii");
    if (!(to >= from)) rs.fail("to_rim", "must be >= from_rim");
    const int count = static_cast<int>(std::floor((to - from) / step + 1e-9)) + 1;
    if (count > 1000) rs.fail("step_rim", "more than 1000 rings");
    rings.distances_rim.clear();
    for (int i = 0; i < count; ++i) rings.distances_rim.push_back(from + i * step);
  }
  if (auto n = rs.integer("azimuths", Range::closed(16, 1 << 16))) {
    if (*n % 2) rs.fail("azimuths", "must be even, got " + std::to_string(*n));
    rings.azimuths = static_cast<int>(*n);
  }
  const int half = rings.azimuths / 2;
  if (auto b = rs.index_band("fit_band")) rings.fit_band = Band{(*b)[0], (*b)[1]};
  if (auto b = rs.index_band("noise_band")) rings.noise_band = Band{(*b)[0], (*b)[1]};
  if (rings.fit_band.hi > half)
    rs.fail("fit_band", "reaches past N/2 = " + std::to_string(half) +
                            " (azimuths = " + std::to_string(rings.azimuths) + ")");
  if (rings.noise_band.hi > half)
    rs.fail("noise_band", "reaches past N/2 = " + std::to_string(half) +
                              " (azimuths = " + std::to_string(rings.azimuths) + ")");
  rings.sampling = rs.choice_or("interpolation", rings.sampling, kInterpolationNames);
  rings.unwrap_inner_rim =
      rs.number_or("unwrap_inner_rim", rings.unwrap_inner_rim, Range::positive(), "rim radii");
  rings.unwrap_rows =
      static_cast<int>(rs.integer_or("unwrap_rows", rings.unwrap_rows, Range::closed(2, 4096)));
}

// One [[craters]] table: its name (unique as a file name: `stems` holds those taken), where the
// crater is (longitude and latitude on an equirectangular map, the centre pixel on a plain one)
// and its rim radius.
CraterSpec read_crater(const config::Table& c, std::size_t index, const Site& site,
                       std::set<std::string>& stems) {
  CraterSpec crater;
  crater.name = c.string_or("name", "crater" + std::to_string(index + 1));
  if (!stems.insert(crater_file_stem(crater.name)).second)
    c.fail("name", "\"" + crater.name + "\" is used twice (or maps to the same file name)");
  if (!c.has("rim_radius_km")) c.missing("rim_radius_km", "the rim radius in km");
  crater.rim_radius_km = *c.number("rim_radius_km", Range::positive(), "km");
  if (site.map.projection == MapProjection::Equirectangular) {
    if (c.has("center_px"))
      c.fail("center_px", "is for a plain map; a crater on an equirectangular map has lon, lat");
    crater.lon_deg = c.required_number("lon", {}, "deg");
    crater.lat_deg = c.required_number("lat", Range::closed(-90.0, 90.0), "deg");
    const double outer = site.rings.distances_rim.back() * crater.rim_radius_km;
    if (outer >= 0.5 * kPi * site.body_radius_km)
      c.fail("rim_radius_km", "the outermost ring (" + format_number(outer) +
                                  " km) reaches past a quarter of the globe");
  } else {
    for (const char* key : {"lon", "lat"})
      if (c.has(key))
        c.fail(key, "is for an equirectangular map; a crater on a plain map has center_px");
    const auto p = c.array<2>("center_px", "px");
    if (!p) c.missing("center_px", "the crater centre [x, y] in pixels");
    crater.center_px = {(*p)[0], (*p)[1]};
  }
  return crater;
}

}  // namespace

std::vector<std::string> site_keys() {
  return site_schema().keys();
}

Site parse_site(const std::string& toml_text, const std::filesystem::path& origin_path,
                std::vector<std::string>* /*warnings*/) {
  const config::Document doc(toml_text, origin_path.string(), site_schema());
  const config::Table top = doc.root();
  Site site;
  site.config_path = origin_path;
  site.name = top.string_or("name", origin_path.stem().string());
  if (site.name.empty()) top.fail("name", "must not be empty");
  site.body_radius_km = top.number_or("body_radius_km", 0.0, Range::positive(), "km");
  read_map(top.table("map"), top, origin_path, site);
  read_rings(top.table("rings"), site.rings);
  const std::vector<config::Table> craters = top.tables("craters");
  if (craters.empty()) top.fail("[[craters]]", "missing (at least one crater is required)");
  std::set<std::string> stems;
  for (std::size_t i = 0; i < craters.size(); ++i)
    site.craters.push_back(read_crater(craters[i], i, site, stems));
  return site;
}

Site load_site(const std::filesystem::path& site_toml, std::vector<std::string>* warnings) {
  return parse_site(config::read_text(site_toml), site_toml, warnings);
}

}  // namespace ejecta
