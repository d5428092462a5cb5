from glob import glob

from setuptools import Extension, find_packages, setup

package_name = 'formclosure_ros'

setup(
    name=package_name,
    version='0.1.0',
    # Only the library: never the tests nor colcon's / the venv's output trees.
    packages=find_packages(exclude=[
        'test', 'test.*', 'tests', 'tests.*',
        'build', 'build.*', 'install', 'install.*', 'log', 'log.*',
        'formclosure_interfaces', 'formclosure_interfaces.*', 'tools', 'tools.*',
    ]),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.rviz')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py') + glob('launch/*.launch.xml')),
        ('share/' + package_name + '/meshes', glob('meshes/*')),
        ('share/' + package_name + '/hands', glob('hands/*.urdf')),
    ],
    # Liu's ray-shooting LP in C, loaded with ctypes (no Python API); closure.py uses HiGHS without it.
    ext_modules=[Extension('formclosure_ros.solver._ray_lp', ['formclosure_ros/solver/_ray_lp.c'],
                           extra_compile_args=['-O2'], libraries=['m'])],
    install_requires=['setuptools'],
    # pip names of the optional parts (package.xml lists them as test_depend): --plot, make benchmark.
    extras_require={
        'plot': ['matplotlib'],
        'benchmark': ['psutil'],
        'test': ['pytest', 'pyyaml', 'flake8', 'matplotlib', 'psutil'],
    },
    zip_safe=False,
    maintainer='formclosure_ros maintainers',
    maintainer_email='maintainers@formclosure-ros.dev',
    description=('Fingertip positions for a form-closure grasp on a polyhedral object '
                 '(Ding, Liu and Wang, ICRA 2001).'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'formclosure-plan = formclosure_ros.cli.plan:main',
            'formclosure-batch = formclosure_ros.cli.batch:main',
            'grasp_planner_node = formclosure_ros.ros.node:main',
            'formclosure-demo-client = formclosure_ros.ros.demo_client:main',
        ],
    },
)
