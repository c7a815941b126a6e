
set(headers

        "pythonfmu/fmu_except.hpp"
        "pythonfmu/Logger.hpp"

        "pythonfmu/SlaveInstance.hpp"
        "pythonfmu/PyState.hpp"
        )

set(sources
        "pythonfmu/fmi2.cpp"
        "pythonfmu/PySlaveInstance.cpp"
        )

add_library(pythonfmu-export ${sources} ${headers})
target_compile_features(pythonfmu-export PUBLIC "cxx_std_17")

# formation-fmu: the FMI 2.0 headers are the native FMUs' (one copy in the repository)
target_include_directories(pythonfmu-export PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}" "${FMI2_HEADERS}")

target_link_libraries (pythonfmu-export PRIVATE Python3::Module)

if (WIN32)
  set_target_properties(pythonfmu-export
          PROPERTIES
          RUNTIME_OUTPUT_DIRECTORY_RELEASE "${CMAKE_BINARY_DIR}/binaries/${TARGET_PLATFORM}"
          )
else ()
  set_target_properties(pythonfmu-export
          PROPERTIES
          LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/binaries/${TARGET_PLATFORM}"
          )
endif ()
