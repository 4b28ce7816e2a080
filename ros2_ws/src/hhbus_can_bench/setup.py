"""ament_python packaging of hhbus_can_bench (built by tools/setup.sh with colcon)."""
import os

from setuptools import find_packages, setup

package_name = 'hhbus_can_bench'
here = os.path.dirname(os.path.abspath(__file__))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(where=here, exclude=['test', 'test.*']),
    package_data={package_name: ['dbc/*.dbc']},
    include_package_data=False,
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/dbc', ['hhbus_can_bench/dbc/hhbus_bench.dbc']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='hhbus developers',
    maintainer_email='hhbus-dev@hhbus.org',
    description='The CAN link to an HST bench: DBC, codec, gateway node (the plant over CAN), bench simulator.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'can_gateway_node = hhbus_can_bench.gateway_node:main',
        ],
        # the TCP CAN FD segment as a python-can interface: can.Bus(interface="hhbus_tcp",
        # channel="127.0.0.1:29536"), and python -m can.logger / can.viewer / can.player -i hhbus_tcp
        'can.interface': [
            'hhbus_tcp = hhbus_can_bench.buses:TcpBus',
        ],
    },
)
