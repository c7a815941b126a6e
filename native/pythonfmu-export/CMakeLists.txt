cmake_minimum_required(VERSION 3.18)
project(pythonfmu-export)

# ==============================================================================
# Build settings
# ==============================================================================

set(BUILD_SHARED_LIBS ON)

# ==============================================================================
# Global internal configuration
# ==============================================================================

if (MSVC)
  # https://stackoverflow.com/questions/14172856/compile-with-mt-instead-of-md-using-cmake
  set(CompilerFlags
          CMAKE_CXX_FLAGS
          CMAKE_CXX_FLAGS_DEBUG
          CMAKE_CXX_FLAGS_RELEASE
          CMAKE_C_FLAGS
          CMAKE_C_FLAGS_DEBUG
          CMAKE_C_FLAGS_RELEASE
          )
  foreach (CompilerFlag ${CompilerFlags})
    string(REPLACE "/MD" "/MT" ${CompilerFlag} "${${CompilerFlag}}")
  endforeach ()
endif ()

# Automatically export all symbols in Windows DLLs.
set(CMAKE_WINDOWS_EXPORT_ALL_SYMBOLS ON)

# ==============================================================================
# Dependencies
# ==============================================================================

# Force to use stable Python ABI https://docs.python.org/3/c-api/stable.html
option (USE_PYTHON_SABI "Use Python stable ABI" ON)
# formation-fmu: PYTHONFMU_PYTHON_INCLUDE_DIR (the building interpreter's own
# sysconfig include folder, passed by formation_fmu.build.wrapper) replaces
# FindPython on Linux and macOS: the library links no libpython there, it only needs
# the headers, and FindPython takes the first python3.X-config on PATH (another
# Python's, or a pyenv shim that fails) when no Interpreter component is asked for.
if (PYTHONFMU_PYTHON_INCLUDE_DIR AND NOT WIN32)
  if (NOT EXISTS "${PYTHONFMU_PYTHON_INCLUDE_DIR}/Python.h")
    message(FATAL_ERROR "no Python.h in PYTHONFMU_PYTHON_INCLUDE_DIR=${PYTHONFMU_PYTHON_INCLUDE_DIR}")
  endif ()
  if (USE_PYTHON_SABI)
    add_compile_definitions(Py_LIMITED_API)
  endif ()
  add_library(Python3::Module INTERFACE IMPORTED)
  set_target_properties(Python3::Module PROPERTIES
          INTERFACE_INCLUDE_DIRECTORIES "${PYTHONFMU_PYTHON_INCLUDE_DIR}")
  message("Python headers: ${PYTHONFMU_PYTHON_INCLUDE_DIR}")
elseif (USE_PYTHON_SABI AND CMAKE_VERSION VERSION_GREATER_EQUAL 3.26)
  add_compile_definitions(Py_LIMITED_API)
  find_package(Python3 REQUIRED COMPONENTS Development.SABIModule)
  add_library (Python3::Module ALIAS Python3::SABIModule)
else ()
  find_package(Python3 REQUIRED COMPONENTS Development.Module)
endif ()

if (WIN32)
  set(TARGET_PLATFORM win)
elseif (APPLE)
  set(TARGET_PLATFORM darwin)
else ()
  set(TARGET_PLATFORM linux)
endif ()

if ("${CMAKE_SIZEOF_VOID_P}" STREQUAL "8")
  set(TARGET_PLATFORM ${TARGET_PLATFORM}64)
else ()
  set(TARGET_PLATFORM ${TARGET_PLATFORM}32)
endif ()

message("Building pythonfmu-export for platform ${TARGET_PLATFORM}")

# formation-fmu: the FMI 2.0 headers (fmi2Functions.h, ...) are not vendored here but taken from
# the native FMUs' folder: fmu_sources/native_fmi of the checkout; formation-fmu's build
# (formation_fmu.build.wrapper) passes the folder it finds (a wheel's copy too).
set(FMI2_HEADERS "${CMAKE_CURRENT_SOURCE_DIR}/../../fmu_sources/native_fmi" CACHE PATH
    "the folder of the FMI 2.0 headers")
if (NOT EXISTS "${FMI2_HEADERS}/fmi2Functions.h")
  message(FATAL_ERROR "FMI2_HEADERS=${FMI2_HEADERS} holds no fmi2Functions.h (pass -DFMI2_HEADERS=.../fmu_sources/native_fmi)")
endif ()

add_subdirectory(src)
