/* TEST FIXTURE: mock of the PX4-generated uORB/topics/control_allocator_status.h (msg/ControlAllocatorStatus.msg field names);
 * see tests/px4_mock/README.md. */
#pragma once

#include <cstdint>

#include <uORB/uORB.h>

struct control_allocator_status_s {
	uint64_t timestamp;
	float unallocated_torque[3];
	float unallocated_thrust[3];
	uint16_t handled_motor_failure_mask;
	uint16_t motor_stop_mask;
	bool torque_setpoint_achieved;
	bool thrust_setpoint_achieved;
	int8_t actuator_saturation[16];
	uint8_t _padding0[2];
};

ORB_DECLARE(control_allocator_status);
