/* TEST FIXTURE: mock of the PX4-generated uORB/topics/vehicle_rates_setpoint.h (msg/versioned/VehicleRatesSetpoint.msg v0 field names);
 * see tests/px4_mock/README.md. */
#pragma once

#include <cstdint>

#include <uORB/uORB.h>

struct vehicle_rates_setpoint_s {
	uint64_t timestamp;
	float roll;
	float pitch;
	float yaw;
	float thrust_body[3];
	bool reset_integral;
	uint8_t _padding0[3];
};

ORB_DECLARE(vehicle_rates_setpoint);
