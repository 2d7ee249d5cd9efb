# The Python module `ejecta` (pybind11): build/python/ejecta/ holds the package, the extension
# _ejecta and the pure-Python layer copied beside it, so PYTHONPATH=build/python imports it.
# Built for the Python that pybind11 finds (Debian's /usr/bin/python3 by default).
# NO_EXTRAS: no link-time optimisation (the library is not built for it; LTO only slows the link).
pybind11_add_module(ejecta_python MODULE NO_EXTRAS src/module.cpp src/convert.cpp src/array_frames.cpp)
set_target_properties(ejecta_python PROPERTIES
  OUTPUT_NAME _ejecta
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/ejecta)
target_link_libraries(ejecta_python PRIVATE ejecta)
target_compile_options(ejecta_python PRIVATE $<$<CXX_COMPILER_ID:GNU>:-Wno-restrict>)
# The extension is a shared object: the static layers it links must be position-independent.
# -fno-semantic-interposition keeps calls within the library direct and inlinable, as without PIC.
foreach(layer ${EJECTA_LAYERS})
  set_target_properties(ejecta_${layer} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  target_compile_options(ejecta_${layer} PRIVATE $<$<CXX_COMPILER_ID:GNU>:-fno-semantic-interposition>)
endforeach()

file(GLOB EJECTA_PYTHON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/ejecta/*.py)
foreach(py ${EJECTA_PYTHON_SOURCES})
  get_filename_component(name ${py} NAME)
  add_custom_command(TARGET ejecta_python POST_BUILD
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${py} ${CMAKE_BINARY_DIR}/python/ejecta/${name})
endforeach()

if(EJECTA_BUILD_TESTS)
  # The pytest suite (python/tests), run from the repository's root on the module just built.
  add_test(NAME python_tests
    COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_BINARY_DIR}/python
            EJECTA_CLI=$<TARGET_FILE:ejecta_cli>
            ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(python_tests PROPERTIES TIMEOUT 900)
endif()
