# TEST FIXTURE: a stand-in for PX4-Autopilot's top-level CMakeLists.txt (see
# tests/px4_mock/README.md). Not PX4 code. It keeps the order of PX4 main (02e73e3b) that
# matters to a module's CMakeLists.txt:
#   1. uorb_headers and prebuild_targets exist (msg/, kconfig.cmake);
#   2. EXTERNAL_MODULES_LOCATION/src and its config_module_list_external are added;
#   3. only then src/lib (perf, systemlib) and platforms/ (px4_work_queue, px4_platform);
#   4. then the in-tree modules of the board configuration (CONFIG_MODULES_<NAME>=y lines of
#      PX4_MOCK_BOARD, mapped to src/modules/<name> as cmake/kconfig.cmake does).
# px4_add_module (cmake/px4_add_module.cmake here) reads the TYPE of every DEPENDS target at
# configure time, as PX4's does: a target defined in step 3 fails from step 2.
#
# Inputs: EXTERNAL_MODULES_LOCATION, PX4_MOCK_BOARD, PX4_MOCK_INCLUDE_DIRS (mock headers and
# the generated px4_parameters.hpp), PX4_MOCK_DEFINITIONS (e.g. PX4_MOCK_API_V1_16).
cmake_minimum_required(VERSION 3.16)
project(px4 C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(MAX_CUSTOM_OPT_LEVEL -O2)
set(PX4_MOCK_STUB ${CMAKE_CURRENT_SOURCE_DIR}/stub.c)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(px4_add_module)
include(px4_add_library)

# PX4's warning set (cmake/px4_add_common_flags.cmake)
add_compile_options(
	-Wall -Wextra -Werror -Warray-bounds -Wcast-align -Wdisabled-optimization -Wdouble-promotion
	-Wfatal-errors -Wfloat-equal -Wformat-security -Winit-self -Wlogical-op -Wpointer-arith
	-Wshadow -Wuninitialized -Wunknown-pragmas -Wunused-variable -Wno-missing-field-initializers
	-Wno-unused-parameter -Wformat=1 -Wunused-but-set-variable -fno-common -fno-strict-aliasing
	$<$<COMPILE_LANGUAGE:C>:-Wnested-externs> $<$<COMPILE_LANGUAGE:C>:-Wstrict-prototypes>
	$<$<COMPILE_LANGUAGE:CXX>:-Wreorder> $<$<COMPILE_LANGUAGE:CXX>:-fcheck-new>
	$<$<COMPILE_LANGUAGE:CXX>:-fno-rtti> $<$<COMPILE_LANGUAGE:CXX>:-fno-exceptions>
)
add_definitions(-D__STDC_FORMAT_MACROS)

# 1. defined before the external modules in PX4 too
add_custom_target(uorb_headers)
add_library(prebuild_targets INTERFACE)
target_include_directories(prebuild_targets INTERFACE ${PX4_MOCK_INCLUDE_DIRS})
target_compile_definitions(prebuild_targets INTERFACE ${PX4_MOCK_DEFINITIONS})

set(config_module_list)
if(PX4_MOCK_BOARD)
	file(STRINGS ${PX4_MOCK_BOARD} board_lines REGEX "^CONFIG_MODULES_[A-Z0-9_]+=y$")
	foreach(line ${board_lines})
		string(REGEX REPLACE "^CONFIG_MODULES_([A-Z0-9_]+)=y$" "\\1" module ${line})
		string(TOLOWER ${module} module)
		if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/src/modules/${module})
			list(APPEND config_module_list modules/${module})
		else()
			message(FATAL_ERROR "Couldn't find path for ${module}")
		endif()
	endforeach()
endif()

# 2. external modules (PX4 CMakeLists.txt: "external modules", before "subdirectories")
set(EXTERNAL_MODULES_LOCATION "" CACHE STRING "External modules source location")
if(NOT EXTERNAL_MODULES_LOCATION STREQUAL "")
	message(STATUS "External modules: ${EXTERNAL_MODULES_LOCATION}")
	add_subdirectory("${EXTERNAL_MODULES_LOCATION}/src" external_modules)
	foreach(external_module ${config_module_list_external})
		add_subdirectory(${EXTERNAL_MODULES_LOCATION}/src/${external_module} external_modules/${external_module})
	endforeach()
endif()

# 3. libraries and platform
add_library(parameters_interface INTERFACE)
add_library(events_interface INTERFACE)
add_subdirectory(src/lib EXCLUDE_FROM_ALL)
add_subdirectory(platforms EXCLUDE_FROM_ALL)

# 4. in-tree modules
foreach(module ${config_module_list})
	add_subdirectory(src/${module})
endforeach()
