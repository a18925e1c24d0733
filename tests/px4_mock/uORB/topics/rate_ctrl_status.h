/* TEST FIXTURE: mock of the PX4-generated uORB/topics/rate_ctrl_status.h (msg/RateCtrlStatus.msg field names);
 * see tests/px4_mock/README.md. */
#pragma once

#include <cstdint>

#include <uORB/uORB.h>

struct rate_ctrl_status_s {
	uint64_t timestamp;
	float rollspeed_integ;
	float pitchspeed_integ;
	float yawspeed_integ;
	uint8_t _padding0[4];
};

ORB_DECLARE(rate_ctrl_status);
