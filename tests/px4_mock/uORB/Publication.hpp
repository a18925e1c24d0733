/* TEST FIXTURE: minimal mock of PX4's uORB/Publication.hpp (see tests/px4_mock/README.md).
 * As in PX4: advertised on advertise() or the first publish(), unadvertised when destroyed
 * (PublicationBase's destructor, for queue-length-1 topics), so orb_exists() tells whether a
 * publisher is alive. */
#pragma once

#include <uORB/uORB.h>

namespace uORB
{
template<typename T>
class Publication
{
public:
	explicit Publication(const orb_metadata *meta) : _meta(meta) {}
	Publication(const Publication &) = delete;
	Publication &operator=(const Publication &) = delete;

	~Publication()
	{
		if (_advertised) {
			px4_mock_orb_unadvertise(_meta);
		}
	}

	bool advertised() const { return _advertised; }

	bool advertise()
	{
		if (!_advertised) {
			px4_mock_orb_advertise(_meta);
			_advertised = true;
		}

		return true;
	}

	bool publish(const T &data)
	{
		static_assert(sizeof(T) > 0, "complete message type");
		advertise();
		px4_mock_orb_publish(_meta, &data);
		return true;
	}

	orb_id_t get_topic() const { return _meta; }

private:
	const orb_metadata *_meta;
	bool _advertised{false};
};
} // namespace uORB
