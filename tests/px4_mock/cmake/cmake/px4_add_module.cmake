# TEST FIXTURE: mock of PX4's cmake/px4_add_module.cmake (see tests/px4_mock/README.md): the
# same arguments, the same errors for unknown or missing ones, and the same configure-time
# read of each DEPENDS target's TYPE (cmake/px4_add_module.cmake:236 of PX4 main), which
# fails with 'get_target_property() called with non-existent target' for a target that is
# defined later (px4_work_queue, from an EXTERNAL_MODULES_LOCATION module).
function(px4_add_module)
	cmake_parse_arguments(ARG "EXTERNAL;DYNAMIC;UNITY_BUILD" "MODULE;MAIN;STACK_MAIN;STACK_MAX;PRIORITY"
		"COMPILE_FLAGS;LINK_FLAGS;SRCS;INCLUDES;DEPENDS;MODULE_CONFIG" ${ARGN})
	if(ARG_UNPARSED_ARGUMENTS)
		message(FATAL_ERROR "px4_add_module: unparsed ${ARG_UNPARSED_ARGUMENTS}")
	endif()
	foreach(required MODULE MAIN)
		if(NOT ARG_${required})
			message(FATAL_ERROR "px4_add_module requires argument ${required}")
		endif()
	endforeach()

	add_library(${ARG_MODULE} STATIC EXCLUDE_FROM_ALL ${ARG_SRCS})
	add_dependencies(${ARG_MODULE} uorb_headers)
	target_link_libraries(${ARG_MODULE} PRIVATE prebuild_targets px4_platform systemlib perf
		events_interface parameters_interface)
	target_compile_definitions(${ARG_MODULE} PRIVATE PX4_MAIN=${ARG_MAIN}_app_main MODULE_NAME="${ARG_MAIN}")
	if(ARG_COMPILE_FLAGS)
		target_compile_options(${ARG_MODULE} PRIVATE ${ARG_COMPILE_FLAGS})
	endif()
	if(ARG_INCLUDES)
		target_include_directories(${ARG_MODULE} PRIVATE ${ARG_INCLUDES})
	endif()
	foreach(dep ${ARG_DEPENDS})
		get_target_property(dep_type ${dep} TYPE)
		if((${dep_type} STREQUAL "STATIC_LIBRARY") OR (${dep_type} STREQUAL "INTERFACE_LIBRARY"))
			target_link_libraries(${ARG_MODULE} PRIVATE ${dep})
		else()
			add_dependencies(${ARG_MODULE} ${dep})
		endif()
	endforeach()
	foreach(config ${ARG_MODULE_CONFIG})
		if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${config})
			message(FATAL_ERROR "px4_add_module: MODULE_CONFIG ${config} not found")
		endif()
		set_property(GLOBAL APPEND PROPERTY PX4_MODULE_CONFIG_FILES ${CMAKE_CURRENT_SOURCE_DIR}/${config})
	endforeach()
endfunction()
