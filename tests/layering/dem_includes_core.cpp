// Compiled against ejecta_dem alone: a DEM source may include the core layer's headers.
#include "ejecta/core/error.hpp"
#include "ejecta/dem/system.hpp"
