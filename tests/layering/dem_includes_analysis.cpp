// Compiled against ejecta_dem alone: the DEM does not depend on the image analysis, so this
// include must not be found (the layering test expects the compiler's "No such file").
#include "ejecta/analysis/analysis.hpp"
#include "ejecta/dem/system.hpp"
