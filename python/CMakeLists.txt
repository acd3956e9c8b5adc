# The Python module: the package python/vkdps with its compiled part
# vkdps/_vkdps (pybind11, Debian's pybind11-dev), built into
# build/python/vkdps so that PYTHONPATH=build/python imports it, and installed
# where the prefix's python3 finds it (VKDPS_PYTHON_INSTALL_DIR).
# Debian's own python3 (the one its python3-numpy and python3-pytest serve),
# not another found earlier on PATH, unless one is named.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python3 COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.10 CONFIG QUIET)
if(NOT Python3_FOUND OR NOT pybind11_FOUND)
  message(STATUS "pybind11 or Python's headers not found: the Python module is not built "
                 "(scripts/install_deps.sh --python installs them)")
  return()
endif()

# NO_EXTRAS: no link-time optimisation (minutes of serial LTRANS for no measured gain).
pybind11_add_module(vkdps_python MODULE NO_EXTRAS vkdps_module.cpp reconstruction.cpp)
set_target_properties(vkdps_python PROPERTIES OUTPUT_NAME _vkdps
                                              LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/vkdps)
target_include_directories(vkdps_python PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(vkdps_python PRIVATE vkdps_recon vkdps_io)
target_compile_options(vkdps_python PRIVATE ${VKDPS_WARNINGS})
set(VKDPS_PYTHON_FILES __init__.py __init__.pyi py.typed)
foreach(file ${VKDPS_PYTHON_FILES})
  configure_file(vkdps/${file} ${CMAKE_CURRENT_BINARY_DIR}/vkdps/${file} COPYONLY)
endforeach()
set(VKDPS_PYTHON_DIR ${CMAKE_CURRENT_BINARY_DIR} PARENT_SCOPE)
set(VKDPS_PYTHON ${Python3_EXECUTABLE} PARENT_SCOPE)

# Debian's python3 looks in PREFIX/lib/python3.X/dist-packages for PREFIX
# /usr/local (and in /usr/lib/python3/dist-packages for its own packages).
set(VKDPS_PYTHON_INSTALL_DIR lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/dist-packages
    CACHE STRING "Where cmake --install puts the Python package, relative to the prefix")
install(TARGETS vkdps_python LIBRARY DESTINATION ${VKDPS_PYTHON_INSTALL_DIR}/vkdps COMPONENT python)
list(TRANSFORM VKDPS_PYTHON_FILES PREPEND vkdps/)
install(FILES ${VKDPS_PYTHON_FILES} DESTINATION ${VKDPS_PYTHON_INSTALL_DIR}/vkdps COMPONENT python)
