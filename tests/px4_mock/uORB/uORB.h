/* TEST FIXTURE: minimal mock of PX4's uORB/uORB.h (see tests/px4_mock/README.md). */
#pragma once

#include <cstdint>

struct orb_metadata {
	const char *o_name;
	const uint16_t o_size;
	const uint16_t o_size_no_padding;
	uint32_t message_hash;
	uint16_t o_id;
	uint8_t o_queue;
};

typedef const struct orb_metadata *orb_id_t;

#define ORB_ID(_name) (&__orb_##_name)
#define ORB_DECLARE(_name) extern "C" const struct orb_metadata __orb_##_name

namespace uORB
{
class SubscriptionCallback;
}

/* PX4_OK if instance of the topic is advertised (a publisher exists), as uORB::Manager::orb_exists */
int orb_exists(const struct orb_metadata *meta, int instance);

/* in-process topic store of the mock runtime (px4_mock_runtime.cpp) */
void px4_mock_orb_advertise(const orb_metadata *meta);
void px4_mock_orb_unadvertise(const orb_metadata *meta);
unsigned px4_mock_orb_generation(const orb_metadata *meta);
bool px4_mock_orb_copy(const orb_metadata *meta, void *dst);
void px4_mock_orb_publish(const orb_metadata *meta, const void *data);
void px4_mock_orb_register_callback(const orb_metadata *meta, uORB::SubscriptionCallback *callback);
void px4_mock_orb_unregister_callback(uORB::SubscriptionCallback *callback);
